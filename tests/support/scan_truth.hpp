// Reader for r2dsim's --scan-truth file: one JSON object per scan block the simulator sent.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace r2d::test_support {

/// One line of the truth file.
struct TruthScan {
    std::int64_t seq = 0;
    std::int64_t timestamp_ms = 0;
    std::string command;  ///< "MD", "ME", "GD", ...
    int start_step = 0;
    int end_step = 0;
    int cluster = 1;
    std::vector<std::int64_t> ranges_mm;    ///< values exactly as sent
    std::vector<std::int64_t> intensities;  ///< ME only
    std::vector<double> truth_range_m;      ///< the scene's ideal range per value
    bool corrupted = false;
    std::int64_t emit_ns = 0;
    std::int64_t step0_ns = 0;  ///< simulated firing time of step 0 (ns since r2dsim started)
};

/// Reads every complete line of `path`. A final line without its LF (still being written) is
/// ignored. Throws std::runtime_error with the line number on a malformed line.
std::vector<TruthScan> read_truth_file(const std::string& path);

}  // namespace r2d::test_support
