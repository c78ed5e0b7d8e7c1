// r2dlidard's state file ($STATE_DIRECTORY/state.json), through state_from_text: what
// StateStore::load does with the file's text, in memory. Properties: never an exception, a crash
// or a sanitizer report (a file the daemon cannot use must be moved aside, not crash it at every
// start); a refusal names what is wrong; an accepted state is storable (state_to_json) and its
// file reads back to the same file. Flag 6: the JSON value at the first cut nested 10^5 levels
// deeper.
#include "fuzz_util.hpp"

#include "r2d/daemon/state_store.hpp"

#include <string>

namespace {

using nlohmann::json;
using r2d::daemon::CalibrationState;

constexpr std::size_t kHistoryLimit = 1000;
constexpr std::int64_t kSavedNs = 1'797'424'496'123'456'789;

/// What save() writes for `state`.
std::string saved_text(const CalibrationState& state) {
    auto j = r2d::daemon::state_to_json(state, kSavedNs);
    R2D_FUZZ_CHECK(j.has_value(), "an accepted state cannot be stored: " + (j ? std::string() : j.error().message));
    return j->dump(2, ' ', false, json::error_handler_t::replace) + "\n";
}

/// load()'s reading: the state, or nullopt for a refusal (checked to carry a reason).
std::optional<CalibrationState> load_text(const std::string& text) {
    auto parsed = r2d::daemon::state_from_text(text, kHistoryLimit);
    if (!parsed) {
        R2D_FUZZ_CHECK(!parsed.error().message.empty(), "a refusal without a reason");
        return std::nullopt;
    }
    return std::move(*parsed);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    const auto in = r2d::fuzz::ChunkedInput::parse(data, size);
    const std::string text = in.flag6 && !in.picks.empty() ? r2d::fuzz::nested_json(in.stream, in.picks.front())
                                                           : std::string(in.stream);
    const auto state = load_text(text);
    if (!state) return 0;
    // The file save() writes reads back as a state that writes the same file (the first save
    // may replace invalid UTF-8 in texts, hence the comparison from the second generation on).
    const std::string first = saved_text(*state);
    const auto reread = load_text(first);
    R2D_FUZZ_CHECK(reread.has_value(), "the saved file is refused:\n" + first.substr(0, 2000));
    const std::string second = saved_text(*reread);
    const auto third = load_text(second);
    R2D_FUZZ_CHECK(third.has_value() && saved_text(*third) == second, "the saved file does not read back the same:\n" + second.substr(0, 2000));
    return 0;
}
