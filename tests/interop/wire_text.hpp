#pragma once
// Bytes as text for failure messages, shared by the interoperability tests.

#include <cstddef>
#include <string>
#include <string_view>

namespace r2d::interop {

/// A printable rendering of bytes for failure messages: LF as \n, CR as \r, other control and
/// non-ASCII bytes as \xHH, and "..." when longer than `max_chars`.
std::string printable(std::string_view bytes, std::size_t max_chars = 200);

}  // namespace r2d::interop
