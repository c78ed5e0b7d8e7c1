// The protocol's objects as r2dlidard sends them (docs/protocol.md): the DEVICES entries, the
// daemon's members of STATUS, the answers to VERSION, MODE, CALIBRATE and PTU, and every event
// (CALIBRATE, BIAS, DEVICE, SWEEP), each built here from plain values. The document, these
// builders and their table tests (tests/daemon/test_protocol_objects.cpp) sit side by side.
// Answers get their "class" and "id" from the control server; events carry their "class". A
// value that is not defined may be null here: the server leaves nulls out (the protocol has none).
#pragma once

#include "r2d/calib/params.hpp"
#include "r2d/calib/rig_model.hpp"
#include "r2d/daemon/capture.hpp"
#include "r2d/daemon/online_bias.hpp"
#include "r2d/daemon/worker.hpp"
#include "r2d/ptu_d48e/driver.hpp"
#include "r2d/utm30lx/driver.hpp"

#include <nlohmann/json.hpp>

#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace r2d::daemon::protocol {

using nlohmann::json;

// ---- DEVICES ------------------------------------------------------------------------------------

/// The LIDAR's DEVICES entry: name, device and path always; the rest once a driver exists.
[[nodiscard]] json lidar_device(const std::string& path, const std::optional<utm30lx::Status>& status,
                                double scan_rate_hz);
/// The PTU's DEVICES entry; `pan`: the pan model's estimate now, when it has one.
[[nodiscard]] json ptu_device(const std::string& path, const std::optional<ptu_d48e::Status>& status,
                              const std::optional<ptu_d48e::PanEstimate>& pan);

// ---- STATUS -------------------------------------------------------------------------------------

/// STATUS "calibration": the installation in use and where it came from.
struct CalibrationStatus {
    bool calibrated = false;
    std::string pipeline;
    std::int64_t unix_ns = 0;            ///< when it was established; 0: never (no "time")
    std::uint64_t version = 0;           ///< the calibration_version of the clouds
    calib::RigInstallation installation;
    double alpha_sigma_rad = 0.0;        ///< the online estimate's σ
    std::string state_file;
    std::string state_loaded;            ///< StateStore::Source as text
};

/// STATUS "calibration.run": a full calibration in progress.
struct CalibrationRunStatus {
    bool solving = false;                ///< false: collecting sweeps
    std::size_t sweeps_done = 0;
    int sweeps_wanted = 0;
};

/// STATUS "bias": the last online bias decision.
struct BiasStatus {
    std::uint64_t sweep = 0;
    BiasDecision decision;
};

/// Everything the daemon's STATUS members are made of.
struct StatusInputs {
    std::string_view mode;
    json devices = json::array();                  ///< devices(...)
    std::optional<std::string> scheduler;          ///< SchedulerStatus::describe()
    std::optional<CaptureCounters> capture;
    std::optional<SweepProgress> sweep;            ///< the sweep in progress (with capture only)
    CalibrationStatus calibration;
    std::optional<CalibrationRunStatus> run;
    std::optional<BiasStatus> bias;
    std::optional<BiasFilterState> bias_filter;    ///< with the online bias enabled
    JobQueue::Stats worker;
    std::size_t clients = 0;
    std::uint64_t frames_dropped = 0;
    std::optional<std::string> usb_hotplug;        ///< HotplugStatus::describe()
};

/// The daemon's members of STATUS (what it pushes; the server adds "client" and "server" to an answer).
[[nodiscard]] json status(const StatusInputs& in);
/// DEVICES "devices" (and STATUS "devices").
[[nodiscard]] json devices(json lidar, json ptu);

// ---- answers ------------------------------------------------------------------------------------

/// VERSION's daemon members.
[[nodiscard]] json version(std::string_view release);
/// MODE: the mode and pan speed in effect.
[[nodiscard]] json mode_answer(std::string_view mode, double speed_deg_s);
/// CALIBRATE start and cancel.
[[nodiscard]] json calibrate_started(int sweeps);
[[nodiscard]] json calibrate_cancelled();

/// CALIBRATE query's answer.
struct CalibrateQuery {
    bool active = false;     ///< collecting or solving
    bool solving = false;
    std::size_t sweeps_done = 0;
    int sweeps_wanted = 0;
    double progress = 0.0;
    json last;               ///< calibration_record() of the last run; null: none yet
};
[[nodiscard]] json calibrate_query(const CalibrateQuery& q);

/// PTU halt and goto.
[[nodiscard]] json ptu_halted(std::string_view mode);
[[nodiscard]] json ptu_goto(std::optional<double> pan_deg, std::optional<double> tilt_deg);

// ---- events -------------------------------------------------------------------------------------

/// CALIBRATE progress: `stage` "sweep" while sweeps are recorded, "solving" while the pipeline
/// runs; `sweep_ids`, the sweeps collected so far (their ids as in SWEEP, BIAS and CLOUD).
[[nodiscard]] json calibrate_progress(std::string_view stage, const std::vector<std::uint64_t>& sweep_ids,
                                      int sweeps_wanted, double progress, std::string_view pipeline);
/// What a finished run reports as CALIBRATE query's "last": pipeline, ok, seconds, params,
/// covariance, and "failure" (failed) or "metrics" (succeeded, `metrics` = calib::metrics_json).
[[nodiscard]] json calibration_record(const calib::CalibrationResult& result, const json& metrics);
/// CALIBRATE result (an accepted run on the sweeps `sweep_ids`; `metrics` = calib::metrics_json
/// of its outcome).
[[nodiscard]] json calibrate_result(const calib::CalibrationResult& result, const json& metrics,
                                    const std::vector<std::uint64_t>& sweep_ids);
[[nodiscard]] json calibrate_failed(std::string_view reason);
[[nodiscard]] json calibrate_cancelled_event(std::string_view reason);

/// The online α filter's state: STATUS "bias_filter" and the BIAS event's "filter".
[[nodiscard]] json bias_filter(const BiasFilterState& filter);

/// BIAS: the online decision on sweep `sweep_id`, taken at commanded tilt `tilt_rad`.
[[nodiscard]] json bias_event(std::uint64_t sweep_id, const BiasDecision& decision, double tilt_rad,
                              double front_minus_followed_rad);

/// DEVICE: a change of state, or an error without one ("lidar" or "ptu").
[[nodiscard]] json device_state(std::string_view device, std::string_view state, std::string_view reason);
[[nodiscard]] json device_error(std::string_view device, std::string_view error);

/// SWEEP: a 360° sweep ended, complete or not (then with its reason).
[[nodiscard]] json sweep_event(const SweepInfo& info);

}  // namespace r2d::daemon::protocol
