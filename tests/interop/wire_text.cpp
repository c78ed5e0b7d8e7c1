#include "wire_text.hpp"

#include <cstdio>

namespace r2d::interop {

std::string printable(std::string_view bytes, std::size_t max_chars) {
    std::string out;
    for (const char c : bytes.substr(0, max_chars)) {
        if (c == '\n') {
            out += "\\n";
        } else if (c == '\r') {
            out += "\\r";
        } else if (static_cast<unsigned char>(c) < 0x20 || static_cast<unsigned char>(c) >= 0x7F) {
            char escaped[8];
            std::snprintf(escaped, sizeof escaped, "\\x%02X", static_cast<unsigned char>(c));
            out += escaped;
        } else {
            out.push_back(c);
        }
    }
    if (bytes.size() > max_chars) out += "...";
    return out;
}

}  // namespace r2d::interop
