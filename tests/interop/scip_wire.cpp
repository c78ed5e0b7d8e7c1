#include "scip_wire.hpp"

namespace r2d::interop {

char scip_checksum(std::string_view text) {
    unsigned sum = 0;
    for (const char c : text) sum += static_cast<unsigned char>(c);
    return static_cast<char>((sum & 0x3Fu) + 0x30u);
}

std::vector<WireBlock> split_reply_blocks(std::string_view stream, std::string& trailing) {
    std::vector<WireBlock> blocks;
    WireBlock current;
    current.offset = 0;
    std::size_t line_start = 0;
    for (std::size_t i = 0; i < stream.size(); ++i) {
        if (stream[i] != '\n') continue;
        std::string_view line = stream.substr(line_start, i - line_start);
        if (line.empty()) {
            if (!current.lines.empty()) blocks.push_back(std::move(current));
            current = WireBlock{};
            current.offset = i + 1;
        } else {
            current.lines.emplace_back(line);
        }
        line_start = i + 1;
    }
    trailing = std::string(stream.substr(current.offset));
    return blocks;
}

std::vector<std::string> split_requests(std::string_view stream) {
    std::vector<std::string> requests;
    std::string current;
    for (const char c : stream) {
        if (c == '\n' || c == '\r') {
            if (!current.empty()) requests.push_back(std::move(current));
            current.clear();
        } else {
            current.push_back(c);
        }
    }
    if (!current.empty()) requests.push_back(current + " (unterminated)");
    return requests;
}

std::vector<std::string> check_reply_framing(std::string_view stream) {
    std::vector<std::string> problems;
    if (const auto cr = stream.find('\r'); cr != std::string_view::npos) {
        problems.push_back("CR byte at offset " + std::to_string(cr) +
                           " (SCIP replies must use LF only): '" +
                           printable(stream.substr(cr >= 20 ? cr - 20 : 0, 60)) + "'");
    }
    std::string trailing;
    const auto blocks = split_reply_blocks(stream, trailing);
    for (const auto& block : blocks) {
        const std::string where = "block at offset " + std::to_string(block.offset) + " (echo '" +
                                  printable(block.lines.front(), 40) + "')";
        if (block.lines.size() < 2) {
            problems.push_back(where + ": no status line");
            continue;
        }
        const std::string& status = block.lines[1];
        if (status.size() != 3 || scip_checksum(status.substr(0, 2)) != status[2]) {
            problems.push_back(where + ": bad status line '" + printable(status) + "' (expected 2 " +
                               "characters and their checksum '" +
                               std::string(1, scip_checksum(status.substr(0, 2))) + "')");
        }
        const std::string& echo = block.lines.front();
        const bool info_block = echo.rfind("PP", 0) == 0 || echo.rfind("VV", 0) == 0 ||
                                echo.rfind("II", 0) == 0;
        for (std::size_t i = 2; i < block.lines.size(); ++i) {
            const std::string& line = block.lines[i];
            const std::string line_where = where + " line " + std::to_string(i) + " '" +
                                           printable(line, 80) + "'";
            if (info_block) {
                if (line.size() < 3 || line[line.size() - 2] != ';') {
                    problems.push_back(line_where + ": info line without ';' + checksum");
                } else if (scip_checksum(std::string_view(line).substr(0, line.size() - 2)) !=
                           line.back()) {
                    problems.push_back(
                        line_where + ": checksum '" + std::string(1, line.back()) + "', expected '" +
                        scip_checksum(std::string_view(line).substr(0, line.size() - 2)) + "'");
                }
                continue;
            }
            if (line.size() < 2 || line.size() > 65) {
                problems.push_back(line_where + ": length " + std::to_string(line.size()) +
                                   " (a data line holds 1..64 characters plus the checksum)");
                continue;
            }
            const char expected = scip_checksum(std::string_view(line).substr(0, line.size() - 1));
            if (expected != line.back()) {
                problems.push_back(line_where + ": checksum '" + std::string(1, line.back()) +
                                   "', expected '" + std::string(1, expected) + "'");
            }
        }
    }
    return problems;
}

}  // namespace r2d::interop
