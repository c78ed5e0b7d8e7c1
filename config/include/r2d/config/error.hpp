// The error every configuration reader returns (kept apart from the TOML reader so that code
// which only reports errors does not include toml++).
#pragma once

#include <string>

namespace r2d::config {

/// A configuration error: "FILE:LINE:COLUMN: key 'a.b': what is wrong".
struct ConfigError {
    std::string message;
};

}  // namespace r2d::config
