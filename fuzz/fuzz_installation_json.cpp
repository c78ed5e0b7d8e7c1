// The installation JSON (calib::installation_from_json): r2dcalib's --initial file, read as
// r2dcalib reads it (text::parse_json_bounded at 32 levels, an object with "installation"),
// and the schema of the state file's installation. Properties: never an exception or a sanitizer
// report; a refusal names its key and leaves the installation as it was; an accepted
// installation written with installation_json reads back bit for bit. Flag 6: the JSON value at the
// first cut nested 10^5 levels deeper.
#include "fuzz_util.hpp"

#include "r2d/calib/json.hpp"
#include "r2d/common/json_text.hpp"

#include <bit>
#include <string>
#include <variant>

namespace {

using r2d::calib::RigInstallation;

std::string bits(const RigInstallation& r) {
    std::string s;
    auto add = [&s](double v) { s += std::to_string(std::bit_cast<std::uint64_t>(v)) + " "; };
    add(r.alpha_rad);
    add(r.gamma_rad);
    add(r.psi_rad);
    for (int i = 0; i < 3; ++i) add(r.t_m[i]);
    add(r.range_offset_m);
    add(r.latency_s);
    for (int i = 0; i < 3; ++i) add(r.tilt_lever_arm_m[i]);
    add(r.tilt_zero_error_rad);
    for (int i = 0; i < 3; ++i) add(r.tilt_axis[i]);
    return s;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    const auto in = r2d::fuzz::ChunkedInput::parse(data, size);
    const std::string text = in.flag6 && !in.picks.empty() ? r2d::fuzz::nested_json(in.stream, in.picks.front())
                                                           : std::string(in.stream);
    auto parsed = r2d::text::parse_json_bounded(text, 32);
    if (!parsed) {
        R2D_FUZZ_CHECK(!parsed.error().message.empty(), "a refusal of the text without a reason");
        return 0;
    }
    const nlohmann::json& j = *parsed;
    if (!j.is_object() || !j.contains("installation")) return 0;
    RigInstallation defaults;
    defaults.alpha_rad = 0.01;  // absent keys take these
    defaults.t_m = {0.1, 0.2, 0.3};
    const auto read = r2d::calib::installation_from_json(j["installation"], defaults);
    if (!read) {
        R2D_FUZZ_CHECK(!read.error().message.empty(), "a refusal without a reason");
        return 0;
    }
    const RigInstallation& rig = *read;
    R2D_FUZZ_CHECK(r2d::calib::is_finite(rig), "an accepted installation is not finite");
    const nlohmann::json written = r2d::calib::installation_json(rig);
    const auto back = r2d::calib::installation_from_json(nlohmann::json::parse(written.dump()));
    R2D_FUZZ_CHECK(back.has_value(), "the written installation is refused: " + (back ? std::string() : back.error().message));
    R2D_FUZZ_CHECK(bits(*back) == bits(rig), "the written installation reads back differently: " + written.dump());
    return 0;
}
