#include "r2d/common/text.hpp"

#include <arpa/inet.h>

#include <algorithm>
#include <cstdio>

namespace r2d::text {

std::string escaped_preview(std::string_view bytes, std::size_t max_bytes) {
    std::string out = "'";
    for (std::size_t i = 0; i < bytes.size() && i < max_bytes; ++i) {
        const auto c = static_cast<unsigned char>(bytes[i]);
        if (c >= 0x20 && c < 0x7f && c != '\\' && c != '\'') {
            out.push_back(static_cast<char>(c));
        } else {
            char buf[8];
            std::snprintf(buf, sizeof buf, "\\x%02x", static_cast<unsigned>(c));
            out += buf;
        }
    }
    out += bytes.size() > max_bytes ? "'..." : "'";
    return out;
}

std::size_t json_nesting_depth(std::string_view text, std::size_t limit) noexcept {
    std::size_t depth = 0;
    std::size_t deepest = 0;
    bool in_string = false;
    for (std::size_t i = 0; i < text.size(); ++i) {
        const char c = text[i];
        if (in_string) {
            if (c == '\\') ++i;
            else if (c == '"') in_string = false;
        } else if (c == '"') {
            in_string = true;
        } else if (c == '[' || c == '{') {
            deepest = std::max(deepest, ++depth);
            if (deepest > limit) return deepest;
        } else if ((c == ']' || c == '}') && depth > 0) {
            --depth;
        }
    }
    return deepest;
}

bool is_ipv4(const std::string& s) noexcept {
    in_addr a{};
    return inet_pton(AF_INET, s.c_str(), &a) == 1;
}

bool is_ipv6(const std::string& s) noexcept {
    in6_addr a{};
    return inet_pton(AF_INET6, s.c_str(), &a) == 1;
}

Result<HostPort> parse_host_port(std::string_view text, int min_port) {
    std::string host;
    std::string_view port_text;
    if (!text.empty() && text.front() == '[') {
        const auto close = text.find(']');
        if (close == std::string_view::npos) return r2d::fail("an IPv6 address lacks its closing ']'");
        host = std::string(text.substr(1, close - 1));
        if (!is_ipv6(host)) return r2d::fail("'" + host + "' is not an IPv6 address");
        if (close + 1 >= text.size() || text[close + 1] != ':') return r2d::fail("no port: expected [ADDRESS]:PORT");
        port_text = text.substr(close + 2);
    } else {
        const auto colon = text.rfind(':');
        if (colon == std::string_view::npos) return r2d::fail("no port: expected HOST:PORT");
        host = std::string(text.substr(0, colon));
        if (host.find(':') != std::string::npos) return r2d::fail("an IPv6 address must be in brackets, e.g. [::1]:PORT");
        if (host.empty()) return r2d::fail("no host: expected HOST:PORT");
        port_text = text.substr(colon + 1);
    }
    if (port_text.empty()) return r2d::fail("no port: expected HOST:PORT");
    long port = 0;
    for (const char c : port_text) {
        if (c < '0' || c > '9' || port > 65535) return r2d::fail("port '" + std::string(port_text) + "' is not a number 1..65535");
        port = port * 10 + (c - '0');
    }
    if (port < min_port || port > 65535)
        return r2d::fail("port " + std::string(port_text) + " is outside " + std::to_string(min_port) + "..65535");
    return HostPort{host, static_cast<std::uint16_t>(port)};
}

std::string host_port_string(const std::string& host, std::uint16_t port) {
    const bool v6 = host.find(':') != std::string::npos;
    return (v6 ? "[" + host + "]" : host) + ":" + std::to_string(port);
}

}  // namespace r2d::text
