#pragma once
// Drives MRPT's CHokuyoURG, an independent SCIP 2.0 client, and keeps what it reported.

#include <atomic>
#include <chrono>
#include <cstdint>
#include <string>
#include <vector>

namespace r2d::interop {

/// Where MRPT connects: a serial device path, or a TCP address.
struct MrptTarget {
    std::string serial_path;  ///< used when non-empty
    std::string tcp_host;
    std::uint16_t tcp_port = 0;
};

/// One CObservation2DRangeScan as MRPT returned it, copied out of MRPT's types.
struct ObservedScan {
    std::vector<float> range_m;
    std::vector<bool> valid;
    std::vector<std::int32_t> intensity;  ///< empty unless has_intensity
    std::vector<float> angle_rad;         ///< CObservation2DRangeScan::getScanAngle(i)
    bool has_intensity = false;
    float aperture_rad = 0.0F;
    bool right_to_left = false;
    float max_range_m = 0.0F;
    std::int64_t stamp_us = 0;  ///< MRPT's observation timestamp, microseconds since its epoch
};

/// A message MRPT logged through its COutputLogger.
struct MrptLogLine {
    std::string level;  ///< DEBUG, INFO, WARN, ERROR
    std::string text;
};

/// Everything one MRPT session produced.
struct MrptRun {
    bool turned_on = false;
    bool turned_off = false;
    bool abandoned = false;  ///< see run_mrpt()
    std::vector<ObservedScan> scans;
    int hardware_errors = 0;  ///< doProcessSimple calls that reported a hardware error
    int polls = 0;            ///< doProcessSimple calls made
    std::vector<MrptLogLine> log;
    /// The requests MRPT says it sent (from its debug log), without the LF.
    std::vector<std::string> sent_commands;
};

/// Runs CHokuyoURG: turnOn(), doProcessSimple() until `wanted_scans` observations arrived or
/// `budget` elapsed, turnOff(), destruction. MRPT messages of level INFO and above are printed
/// to stderr as they come, prefixed "[mrpt LEVEL]"; set R2D_INTEROP_MRPT_DEBUG=1 to print debug
/// messages too (they include every frame received).
///
/// When `abandon` becomes true (the caller's watchdog killed a simulator that kept MRPT busy),
/// the session stops polling and neither turns MRPT off nor destroys it: with the sensor gone,
/// CHokuyoURG's switchLaserOff() reconnects, re-initialises and switches off again, recursing
/// until the stack overflows. The object is leaked instead.
MrptRun run_mrpt(const MrptTarget& target, bool intensity_mode, std::size_t wanted_scans,
                 std::chrono::seconds budget, const std::atomic<bool>& abandon);

}  // namespace r2d::interop
