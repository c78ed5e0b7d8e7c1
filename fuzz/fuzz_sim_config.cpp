// r2dsim's configuration (sim::parse_config over config::parse_toml and toml++). Properties: never
// an exception or a sanitizer report; a refusal names the file; the same text always gives the
// same decision.
#include "fuzz_util.hpp"

#include "r2d/sim/config.hpp"

#include <string>

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    const std::string_view text(reinterpret_cast<const char*>(data), size);
    const auto parsed = r2d::sim::parse_config(text, "fuzz.toml");
    const auto again = r2d::sim::parse_config(text, "fuzz.toml");
    R2D_FUZZ_CHECK(parsed.has_value() == again.has_value(), "the same text accepted once and refused once");
    if (!parsed) {
        const std::string& message = parsed.error().message;
        R2D_FUZZ_CHECK(message.rfind("fuzz.toml:", 0) == 0 && message.size() > 10,
                       "an error that does not name the file: " + r2d::fuzz::escaped(message));
        R2D_FUZZ_CHECK(again.error().message == message, "the same text, two errors");
    }
    return 0;
}
