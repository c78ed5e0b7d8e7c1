// r2dlidard's configuration: one TOML file (config/r2dlidard.toml is the robot's, documented key
// by key; docs/config.md is the schema). Every key is optional and has a default suited to the
// robot; unknown keys and sections are errors; every error reads
// "FILE:LINE:COLUMN: key 'section.key': what is wrong". Read through r2d_config's TableReader.
//
// The sections are plain values in the units their names carry (deg, mm, ms, s, h): the daemon
// maps them onto its components' options. to_json() gives the effective configuration with the
// same section and key names (the control protocol's CONFIG reply, `r2dlidard --check-config`).
#pragma once

#include "r2d/calib/rig_model.hpp"
#include "r2d/common/log.hpp"
#include "r2d/common/result.hpp"
#include "r2d/config/error.hpp"

#include <nlohmann/json.hpp>

#include <array>
#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <string_view>
#include <variant>
#include <vector>

namespace r2d::daemon {

/// Where a device is: a serial device node ("/dev/r2dlidard/lidar") or a TCP endpoint
/// ("tcp://HOST:PORT", e.g. r2dsim or a serial-to-Ethernet converter).
struct DeviceAddress {
    enum class Kind : std::uint8_t { serial, tcp };
    Kind kind = Kind::serial;
    std::string path;         ///< serial: the device node (absolute)
    std::string host;         ///< tcp: a host name, an IPv4 address or an IPv6 address (without brackets)
    std::uint16_t port = 0;   ///< tcp: 1..65535

    [[nodiscard]] bool is_tcp() const noexcept { return kind == Kind::tcp; }
    /// The form the configuration uses: the path, or "tcp://host:port" ("tcp://[::1]:port").
    [[nodiscard]] std::string to_string() const;
    [[nodiscard]] static DeviceAddress serial(std::string path) { return {Kind::serial, std::move(path), {}, 0}; }
    [[nodiscard]] static DeviceAddress tcp(std::string host, std::uint16_t port) {
        return {Kind::tcp, {}, std::move(host), port};
    }
};

/// Parses a device string; on failure, what is wrong (without the key or position).
[[nodiscard]] Result<DeviceAddress> parse_device_address(std::string_view text);

enum class ScanCommand : std::uint8_t { me, md };          ///< "me": distance + intensity; "md": distance only
enum class ScanPattern : std::uint8_t { continuous, step };
enum class StartMode : std::uint8_t { idle, capture, calibrate };
enum class TiltMode : std::uint8_t { tilt, software };
enum class CalibrationPipeline : std::uint8_t { joint, paper };
enum class RunAtStart : std::uint8_t { never, if_uncalibrated, always };

[[nodiscard]] std::string_view to_string(ScanCommand v) noexcept;
[[nodiscard]] std::string_view to_string(ScanPattern v) noexcept;
[[nodiscard]] std::string_view to_string(StartMode v) noexcept;
[[nodiscard]] std::string_view to_string(TiltMode v) noexcept;
[[nodiscard]] std::string_view to_string(CalibrationPipeline v) noexcept;
[[nodiscard]] std::string_view to_string(RunAtStart v) noexcept;

/// `[lidar]`: the Hokuyo UTM-30LX and its driver.
struct LidarSection {
    DeviceAddress device = DeviceAddress::serial("/dev/r2dlidard/lidar");
    ScanCommand scan_command = ScanCommand::me;
    bool stamp_at_rear = false;       ///< the scan stamp marks the rear (-180°) instead of step 0
    double clock_period_s = 60.0;     ///< re-estimate the sensor clock this often; 0: never
    int stream_timeout_ms = 250;      ///< no byte for this long while streaming: the device is lost
    int request_timeout_ms = 1000;    ///< each handshake reply
    int backoff_initial_ms = 100;     ///< reconnect delay, doubled per failure...
    int backoff_max_ms = 5000;        ///< ...up to this
};

/// `[ptu]`: the FLIR PTU-D48E and its driver.
struct PtuSection {
    DeviceAddress device = DeviceAddress::serial("/dev/r2dlidard/ptu");
    int baud = 9600;                        ///< the unit's host rate: 600, 1200, …, 115200 (8N1)
    /// Whether requests cross a paced line before the unit reads them. Absent: true for a serial
    /// device, false for tcp (r2dsim paces only what the unit sends). See request_paced_effective().
    std::optional<bool> request_paced;
    int poll_period_ms = 20;                ///< PP polls for the pan model; 0: back to back
    int query_timeout_ms = 1000;
    int backoff_initial_ms = 200;
    int backoff_max_ms = 5000;
    std::optional<double> pan_acceleration_deg_s2;  ///< absent: the unit's own (PA)
    std::optional<double> tilt_speed_deg_s;         ///< absent: the unit's own (TS)

    [[nodiscard]] bool request_paced_effective() const noexcept {
        return request_paced.value_or(device.kind == DeviceAddress::Kind::serial);
    }
};

/// `[scan]`: how the PTU pans and what the daemon does once the devices are up.
struct ScanSection {
    ScanPattern pattern = ScanPattern::continuous;
    double speed_deg_s = 20.0;     ///< continuous pan speed (also the speed of the moves in step mode)
    double step_deg = 0.5;         ///< step-and-scan: pan step; 180 / step_deg is a whole number
    int scans_per_step = 1;        ///< step-and-scan: scans kept at each step
    int step_settle_ms = 100;      ///< step-and-scan: wait after a step's move ends before its scans count
    StartMode start_mode = StartMode::capture;
};

/// `[correction]`: how the estimated bias α is applied.
struct CorrectionSection {
    /// tilt: the PTU's tilt is commanded to −α quantised to its resolution, the residual is
    /// corrected in software; software: the tilt stays put and α is applied in the projection.
    TiltMode tilt_mode = TiltMode::tilt;
};

/// `[online_bias]`: α re-estimated after every 360° sweep (scan_front), validated on scan_followed.
struct OnlineBiasSection {
    bool enabled = true;
    double k_sigma = 3.0;             ///< the filter's gate: a sweep farther than this many σ of the innovation is held
    double drift_deg_per_hour = 0.01; ///< how much the drift rate may change within an hour
    double cusum_slack = 0.5;         ///< CUSUM slack on the normalised innovation
    double cusum_threshold = 8.0;     ///< CUSUM threshold: a lasting shift smaller than the gate
    double apply_k_sigma = 1.0;       ///< the α in use follows the filter's when they differ by more than this many of its σ
    double deadband_deg = 0.0;        ///< and by more than this
    double max_step_deg = 2.0;        ///< rate limit: the applied α moves at most this far per sweep
    double max_sigma_deg = 0.05;      ///< estimates with a larger σ are rejected
    int min_pairs = 200;              ///< fewer front/followed pairs on the ceiling: rejected
    double mixed_sweep_t = 5.0;       ///< a change of α within a sweep at |t| above this rejects it as mixed
};

/// `[calibration.initial]`: the installation used until a calibration has been recorded (the
/// state file's, once there is one), in display units. Names as calib::RigInstallation's.
struct InitialInstallation {
    double alpha_deg = 0.0;
    double gamma_deg = 0.0;
    double psi_deg = 0.0;
    double tx_mm = 0.0;
    double ty_mm = 0.0;
    double tz_mm = 0.0;
    double drho_mm = 0.0;                               ///< δρ: the true distance is the reading plus this
    double dt_ms = 0.0;                                 ///< δt: the scan stamp is this much later than step 0 fired
    std::array<double, 3> tilt_lever_arm_mm{0.0, 0.0, 0.0};  ///< ℓ: mount origin relative to the tilt axis
    double tilt_zero_error_deg = 0.0;                   ///< τ₀: true tilt = commanded tilt + τ₀
    std::array<double, 3> tilt_axis{0.0, 1.0, 0.0};     ///< k in the head frame (unit length after parsing)

    /// The same in SI, as the calibration engine takes it.
    [[nodiscard]] calib::RigInstallation to_installation() const;
};

/// `[calibration]`: the full calibration.
struct CalibrationSection {
    CalibrationPipeline pipeline = CalibrationPipeline::joint;
    int sweeps = 2;                 ///< 360° sweeps collected per full calibration
    /// The pan speed of each sweep of a calibration in turn (sweep k at entry k mod n), °/s: two
    /// speeds make the timing offset δt observable (under one it is a gauge of the pan zero and
    /// keeps its prior). Empty: every sweep at scan.speed_deg_s. Continuous pan only.
    std::vector<double> pan_speeds_deg_s{20.0, 60.0};
    /// While the LIDAR's scan times have not settled (utm30lx::Scan::timing_settled), a sweep
    /// does not count for a calibration that would estimate δt, for up to this long after the
    /// calibration started, s; then it counts and δt keeps its prior. 0: never wait.
    double timing_settle_wait_s = 120.0;
    double schedule_h = 0.0;        ///< 0: only on request; else every this many hours
    /// Whether a calibration runs before start_mode is entered (ignored when start_mode is
    /// "calibrate", which calibrates once anyway).
    RunAtStart run_at_start = RunAtStart::if_uncalibrated;
    InitialInstallation initial;
};

/// A TCP listen address "HOST:PORT" ("[v6]:PORT"); HOST an IP literal or "localhost".
struct ListenAddress {
    std::string host;
    std::uint16_t port = 0;  ///< 0: any free port (the daemon logs the one it got)
    [[nodiscard]] std::string to_string() const;
    /// 127.0.0.0/8, ::1 or "localhost".
    [[nodiscard]] bool is_loopback() const noexcept;
};

/// Parses a listen address "HOST:PORT" (port 0 allowed); whether it is loopback is the caller's
/// check. On failure, what is wrong (without the key or position).
[[nodiscard]] Result<ListenAddress> parse_listen_address(std::string_view text);

/// `[control]`: the control socket and its clients.
struct ControlSection {
    std::string socket = "/run/r2dlidard.sock";  ///< bound when not socket-activated (systemd/r2dlidard.socket)
    unsigned socket_mode = 0660;                 ///< written "0660" in the file
    std::optional<ListenAddress> tcp;            ///< absent (tcp = ""): no TCP listener
    bool allow_remote = false;                   ///< permit a non-loopback tcp address
    int max_clients = 64;
    int max_request_bytes = 4096;                ///< a longer request line gets an ERROR (the client stays)
    int client_queue_frames = 64;                ///< clouds queued per client beyond which its oldest are dropped...
    std::int64_t client_queue_bytes = 32LL << 20;  ///< ...or this many bytes
};

/// `[record]`: recordings in the sweep file format (docs/sweep-file.md).
struct RecordSection {
    std::string directory;    ///< "": no recording
    bool sweeps = false;      ///< record every complete 360° sweep captured
    int keep = 100;           ///< newest files kept; 0: all
};

/// `[state]`: the persisted calibration state.
struct StateSection {
    std::string directory;    ///< "": $STATE_DIRECTORY (its first entry), else /var/lib/r2dlidard
    int alpha_history = 1000; ///< online α estimates kept
};

/// `[log]`.
struct LogSection {
    log::Level level = log::Level::info;
};

struct DaemonConfig {
    LidarSection lidar;
    PtuSection ptu;
    ScanSection scan;
    CorrectionSection correction;
    OnlineBiasSection online_bias;
    CalibrationSection calibration;
    ControlSection control;
    RecordSection record;
    StateSection state;
    LogSection log;
};

/// Parses TOML text; `source_name` names it in errors (usually the file path).
[[nodiscard]] Result<DaemonConfig> parse_daemon_config(std::string_view text,
                                                                                 std::string_view source_name);
/// Reads and parses a file; a missing or unreadable file is an error naming the path.
[[nodiscard]] Result<DaemonConfig> load_daemon_config(const std::string& path);

/// The effective configuration as JSON: the file's sections and keys (request_paced resolved,
/// control.tcp "" when off, socket_mode as an octal string, the log level by name).
[[nodiscard]] nlohmann::json to_json(const DaemonConfig& config);

/// The dotted keys ("lidar.device", "calibration.initial.alpha_deg") whose effective values
/// differ, sorted: what a reload (SIGHUP) changes.
[[nodiscard]] std::vector<std::string> changed_keys(const DaemonConfig& before, const DaemonConfig& after);

/// The state directory: `state.directory`, else the first entry of `state_directory_env`
/// (pass getenv("STATE_DIRECTORY"); null or empty: unset), else /var/lib/r2dlidard.
[[nodiscard]] std::filesystem::path resolve_state_directory(const StateSection& state,
                                                            const char* state_directory_env);

}  // namespace r2d::daemon
