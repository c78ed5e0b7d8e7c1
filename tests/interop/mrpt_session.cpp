#include "mrpt_session.hpp"

#include <mrpt/hwdrivers/CHokuyoURG.h>
#include <mrpt/obs/CObservation2DRangeScan.h>

#include <cstdlib>
#include <memory>
#include <iostream>
#include <mutex>

namespace r2d::interop {
namespace {

const char* level_name(mrpt::system::VerbosityLevel level) {
    switch (level) {
        case mrpt::system::LVL_DEBUG: return "DEBUG";
        case mrpt::system::LVL_INFO: return "INFO";
        case mrpt::system::LVL_WARN: return "WARN";
        case mrpt::system::LVL_ERROR: return "ERROR";
        default: return "?";
    }
}

std::string without_trailing_newlines(std::string_view text) {
    while (!text.empty() && (text.back() == '\n' || text.back() == '\r')) text.remove_suffix(1);
    return std::string(text);
}

// MRPT logs each request at debug level as "[Hokuyo] sendCmd(): `QT\n`".
void collect_sent_command(const std::string& text, std::vector<std::string>& sent) {
    static constexpr std::string_view marker = "sendCmd(): `";
    const auto at = text.find(marker);
    if (at == std::string::npos) return;
    std::string command = text.substr(at + marker.size());
    if (const auto tick = command.find('`'); tick != std::string::npos) command.resize(tick);
    sent.push_back(without_trailing_newlines(command));
}

ObservedScan copy_observation(const mrpt::obs::CObservation2DRangeScan& observation) {
    ObservedScan scan;
    const std::size_t size = observation.getScanSize();
    scan.has_intensity = observation.hasIntensity();
    scan.aperture_rad = observation.aperture;
    scan.right_to_left = observation.rightToLeft;
    scan.max_range_m = observation.maxRange;
    scan.stamp_us = std::chrono::duration_cast<std::chrono::microseconds>(
                        observation.timestamp.time_since_epoch())
                        .count();
    for (std::size_t i = 0; i < size; ++i) {
        scan.range_m.push_back(observation.getScanRange(i));
        scan.valid.push_back(observation.getScanRangeValidity(i));
        scan.angle_rad.push_back(observation.getScanAngle(i));
        if (scan.has_intensity) scan.intensity.push_back(observation.getScanIntensity(i));
    }
    return scan;
}

}  // namespace

MrptRun run_mrpt(const MrptTarget& target, bool intensity_mode, std::size_t wanted_scans,
                 std::chrono::seconds budget, const std::atomic<bool>& abandon) {
    // Shared with MRPT's log callback, which must stay valid if the laser object is leaked.
    static std::mutex log_mutex;
    auto run_holder = std::make_shared<MrptRun>();
    MrptRun& run = *run_holder;
    const bool print_debug = std::getenv("R2D_INTEROP_MRPT_DEBUG") != nullptr;
    {
        auto laser_owner = std::make_unique<mrpt::hwdrivers::CHokuyoURG>();
        auto& laser = *laser_owner;
        // MRPT's own console output is coloured and interleaves badly with ctest logs: route
        // every message through one callback that prints plain, prefixed lines.
        laser.logging_enable_console_output = false;
        laser.setMinLoggingLevel(mrpt::system::LVL_DEBUG);
        laser.setVerbosityLevelForCallbacks(mrpt::system::LVL_DEBUG);
        laser.logRegisterCallback([run_holder, print_debug](
                                      std::string_view message,
                                      const mrpt::system::VerbosityLevel level,
                                      std::string_view /*logger_name*/,
                                      const mrpt::Clock::time_point /*stamp*/) {
            std::lock_guard lock(log_mutex);
            MrptLogLine line{level_name(level), without_trailing_newlines(message)};
            collect_sent_command(line.text, run_holder->sent_commands);
            if (level != mrpt::system::LVL_DEBUG || print_debug) {
                std::cerr << "[mrpt " << line.level << "] " << line.text << '\n';
            }
            run_holder->log.push_back(std::move(line));
        });

        if (!target.serial_path.empty()) {
            laser.setSerialPort(target.serial_path);
        } else {
            laser.setIPandPort(target.tcp_host, target.tcp_port);
        }
        laser.setIntensityMode(intensity_mode);

        try {
            run.turned_on = laser.turnOn();
        } catch (const std::exception& error) {
            std::cerr << "[interop] CHokuyoURG::turnOn threw: " << error.what() << '\n';
        }
        const auto deadline = std::chrono::steady_clock::now() + budget;
        while (run.turned_on && !abandon && run.scans.size() < wanted_scans &&
               std::chrono::steady_clock::now() < deadline) {
            bool have_observation = false;
            bool hardware_error = false;
            mrpt::obs::CObservation2DRangeScan observation;
            try {
                // Blocks for up to MRPT's comms timeout (~100 ms) when no data is pending.
                laser.doProcessSimple(have_observation, observation, hardware_error);
            } catch (const std::exception& error) {
                std::cerr << "[interop] CHokuyoURG::doProcessSimple threw: " << error.what() << '\n';
                hardware_error = true;
            }
            ++run.polls;
            if (hardware_error) ++run.hardware_errors;
            if (have_observation) run.scans.push_back(copy_observation(observation));
        }
        if (abandon) {
            run.abandoned = true;
            std::cerr << "[interop] abandoning the CHokuyoURG object without turnOff()\n";
            [[maybe_unused]] auto* leaked = laser_owner.release();
        } else {
            try {
                run.turned_off = laser.turnOff();
            } catch (const std::exception& error) {
                std::cerr << "[interop] CHokuyoURG::turnOff threw: " << error.what() << '\n';
            }
        }
    }  // the CHokuyoURG destructor switches the laser off again and closes the stream
    std::cerr << "[interop] MRPT session: turnOn=" << run.turned_on << " scans=" << run.scans.size()
              << " polls=" << run.polls << " hardware_errors=" << run.hardware_errors
              << " turnOff=" << run.turned_off << '\n';
    std::lock_guard lock(log_mutex);
    return run;  // a copy: a leaked laser may still log into *run_holder
}

}  // namespace r2d::interop
