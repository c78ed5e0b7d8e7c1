// ASCII character classes of the PTU's command language, shared by the encoder and the decoder.
// Locale-free on purpose: <cctype> answers by the process's locale, the unit by ASCII.
#pragma once

namespace r2d::ptu::ascii {

constexpr char upper(char c) noexcept { return (c >= 'a' && c <= 'z') ? static_cast<char>(c - 'a' + 'A') : c; }
constexpr bool is_alpha(char c) noexcept { return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z'); }
constexpr bool is_digit(char c) noexcept { return c >= '0' && c <= '9'; }
constexpr bool is_alnum(char c) noexcept { return is_alpha(c) || is_digit(c); }

}  // namespace r2d::ptu::ascii
