// Text helpers with no dependency beyond the standard library and libc, for codecs and drivers
// alike.
#pragma once

#include "r2d/common/result.hpp"

#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>

namespace r2d::text {

/// The first `max_bytes` of `bytes` in single quotes for an error detail or a log line: printable
/// ASCII as is, every other byte (and the quote and backslash) as \xNN, "..." after the quote
/// when cut. A device's garbage must not put control characters into the journal.
[[nodiscard]] std::string escaped_preview(std::string_view bytes, std::size_t max_bytes = 24);

/// Deepest nesting of arrays and objects in JSON text, read without parsing (strings and their
/// escapes skipped; no validation), counting stops once it passes `limit`. nlohmann parses any
/// depth, but copying, comparing and dumping a value recurse once per level, so text nested
/// deep enough overflows the stack later: readers of untrusted JSON check this first
/// (r2d/common/json_text.hpp does both).
[[nodiscard]] std::size_t json_nesting_depth(std::string_view text, std::size_t limit) noexcept;

/// A TCP endpoint as a person writes it: a host name or an IP address, and a port.
struct HostPort {
    std::string host;  ///< without the brackets of an IPv6 address
    std::uint16_t port = 0;
};

/// "HOST:PORT" or "[V6]:PORT" split and checked: a bracketed address must be IPv6, a bare one
/// must not contain ':', and the port must be a decimal number from `min_port` (1 for a peer
/// to connect to, 0 for a listener, which then takes any free port) to 65535. The host is not
/// resolved here; the error says what is wrong in words.
[[nodiscard]] Result<HostPort> parse_host_port(std::string_view text, int min_port = 1);

/// The inverse of parse_host_port: "host:port", an IPv6 address in brackets.
[[nodiscard]] std::string host_port_string(const std::string& host, std::uint16_t port);

/// True when `s` is a numeric IPv4 / IPv6 address (inet_pton's syntax).
[[nodiscard]] bool is_ipv4(const std::string& s) noexcept;
[[nodiscard]] bool is_ipv6(const std::string& s) noexcept;

}  // namespace r2d::text
