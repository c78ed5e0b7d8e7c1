// r2dlidard's configuration (daemon::parse_daemon_config over config::parse_toml and toml++): the
// file an administrator writes. Properties: never an exception or a sanitizer report; a refusal
// names the file (and for a syntax error its line and column); an accepted configuration renders
// as JSON (--check-config) and the same text always gives the same configuration.
#include "fuzz_util.hpp"

#include "r2d/daemon/config.hpp"

#include <string>

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    const std::string_view text(reinterpret_cast<const char*>(data), size);
    const auto parsed = r2d::daemon::parse_daemon_config(text, "fuzz.toml");
    if (!parsed) {
        const std::string& message = parsed.error().message;
        R2D_FUZZ_CHECK(message.rfind("fuzz.toml:", 0) == 0 && message.size() > 10,
                       "an error that does not name the file: " + r2d::fuzz::escaped(message));
        return 0;
    }
    const auto& config = *parsed;
    const nlohmann::json j = r2d::daemon::to_json(config);
    const auto again = r2d::daemon::parse_daemon_config(text, "fuzz.toml");
    R2D_FUZZ_CHECK(again.has_value(), "accepted once, refused the second time");
    const auto& second = *again;
    R2D_FUZZ_CHECK(r2d::daemon::to_json(second) == j, "the same text gives two configurations");
    const auto changed = r2d::daemon::changed_keys(config, second);
    R2D_FUZZ_CHECK(changed.empty(), "changed_keys of a configuration and its twin: " + changed.front());
    return 0;
}
