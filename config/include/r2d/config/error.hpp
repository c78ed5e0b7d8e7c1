// The error every configuration reader returns (kept apart from the TOML reader so that code
// which only reports errors does not include toml++).
#pragma once

#include "r2d/common/result.hpp"

namespace r2d::config {

/// A configuration error: the project's one error type, whose message a configuration reader
/// always starts with the position, "FILE:LINE:COLUMN: key 'a.b': what is wrong" (or
/// "FILE: cannot open the file").
using ConfigError = r2d::Error;

}  // namespace r2d::config
