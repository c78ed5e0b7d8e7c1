#include "support/scan_truth.hpp"

#include <nlohmann/json.hpp>

#include <cmath>
#include <fstream>
#include <sstream>
#include <stdexcept>

namespace r2d::test_support {

std::vector<TruthScan> read_truth_file(const std::string& path) {
    std::ifstream file(path, std::ios::binary);
    if (!file) throw std::runtime_error("cannot open scan-truth file " + path);
    std::stringstream content;
    content << file.rdbuf();
    const std::string text = content.str();

    std::vector<TruthScan> scans;
    std::size_t line_start = 0;
    std::size_t line_number = 0;
    for (std::size_t newline; (newline = text.find('\n', line_start)) != std::string::npos;
         line_start = newline + 1) {
        ++line_number;
        const std::string line = text.substr(line_start, newline - line_start);
        if (line.empty()) continue;
        try {
            const auto json = nlohmann::json::parse(line);
            TruthScan scan;
            scan.seq = json.at("seq").get<std::int64_t>();
            scan.timestamp_ms = json.at("timestamp_ms").get<std::int64_t>();
            scan.command = json.at("command").get<std::string>();
            scan.start_step = json.at("start").get<int>();
            scan.end_step = json.at("end").get<int>();
            scan.cluster = json.at("cluster").get<int>();
            scan.ranges_mm = json.at("ranges_mm").get<std::vector<std::int64_t>>();
            if (json.contains("intensities") && !json.at("intensities").is_null()) {
                scan.intensities = json.at("intensities").get<std::vector<std::int64_t>>();
            }
            if (json.contains("truth_range_m") && !json.at("truth_range_m").is_null()) {
                // null entries (no return) become NaN
                for (const auto& value : json.at("truth_range_m")) {
                    scan.truth_range_m.push_back(value.is_number() ? value.get<double>()
                                                                   : std::nan(""));
                }
            }
            scan.corrupted = json.value("corrupted", false);
            scan.emit_ns = json.value("emit_ns", std::int64_t{0});
            scan.step0_ns = json.value("step0_ns", std::int64_t{0});
            scans.push_back(std::move(scan));
        } catch (const std::exception& error) {
            throw std::runtime_error("scan-truth file " + path + " line " +
                                     std::to_string(line_number) + ": " + error.what());
        }
    }
    return scans;
}

}  // namespace r2d::test_support
