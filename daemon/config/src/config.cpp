#include "r2d/daemon/config.hpp"

#include "r2d/common/text.hpp"
#include "r2d/config/toml_reader.hpp"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/un.h>

#include <toml++/toml.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <numbers>
#include <optional>
#include <sstream>

namespace r2d::daemon {

namespace {

using config::ConfigFailure;
using config::TableReader;

constexpr std::string_view kTcpScheme = "tcp://";
constexpr std::array<int, 9> kPtuBauds{600, 1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200};
constexpr std::string_view kDefaultStateDirectory = "/var/lib/r2dlidard";

/// RFC 1123 host names: dot-separated labels of letters, digits and '-', no label empty or
/// starting or ending with '-'.
bool is_host_name(std::string_view s) {
    if (s.empty() || s.size() > 253) return false;
    std::size_t label = 0;
    char prev = '.';
    for (const char c : s) {
        if (c == '.') {
            if (label == 0 || prev == '-') return false;
            label = 0;
        } else {
            const bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') ||
                            (c == '-' && label > 0);
            if (!ok || ++label > 63) return false;
        }
        prev = c;
    }
    return label > 0 && prev != '-';
}

/// The node of `key` in the reader's table (nullptr when absent); does not mark it as read.
const toml::node* node_of(const TableReader& r, std::string_view key) { return r.table().get(key); }

void read_device(TableReader& r, std::string_view key, DeviceAddress& out) {
    const toml::node* n = r.find(key);
    if (!n) return;
    std::string text;
    r.string(key, text);
    auto parsed = parse_device_address(text);
    if (!parsed) r.fail(*n, key, parsed.error().message);
    out = *parsed;
}

/// initial <= max for a reconnect backoff, failing at whichever key the file gave.
void check_backoff(const TableReader& r, int initial_ms, int max_ms) {
    if (initial_ms <= max_ms) return;
    if (const toml::node* n = node_of(r, "backoff_initial_ms"))
        r.fail(*n, "backoff_initial_ms", "must not exceed backoff_max_ms (" + std::to_string(max_ms) + ")");
    r.fail(*node_of(r, "backoff_max_ms"), "backoff_max_ms",
           "must not be below backoff_initial_ms (" + std::to_string(initial_ms) + ")");
}

template <class Enum>
void read_enum(TableReader& r, std::string_view key, std::initializer_list<std::string_view> names, Enum& out) {
    int i = static_cast<int>(out);
    r.choice(key, names, i);
    out = static_cast<Enum>(i);
}

template <class T>
void read_optional_number(TableReader& r, std::string_view key, std::optional<T>& out, double min, double max) {
    if (!r.find(key)) return;
    double v = 0.0;
    r.number(key, v, min, max);
    out = v;
}

void read_lidar(TableReader& r, LidarSection& s) {
    read_device(r, "device", s.device);
    read_enum(r, "scan_command", {"me", "md"}, s.scan_command);
    r.boolean("stamp_at_rear", s.stamp_at_rear);
    r.number("clock_period_s", s.clock_period_s, 0.0, 86400.0);
    if (s.clock_period_s > 0.0 && s.clock_period_s < 1.0)
        r.fail(*node_of(r, "clock_period_s"), "clock_period_s",
               "must be 0 (never) or at least 1 s: each re-estimation pauses the stream");
    r.integer("stream_timeout_ms", s.stream_timeout_ms, 50, 60'000);
    r.integer("request_timeout_ms", s.request_timeout_ms, 10, 60'000);
    r.integer("backoff_initial_ms", s.backoff_initial_ms, 1, 600'000);
    r.integer("backoff_max_ms", s.backoff_max_ms, 1, 3'600'000);
    check_backoff(r, s.backoff_initial_ms, s.backoff_max_ms);
}

void read_ptu(TableReader& r, PtuSection& s) {
    read_device(r, "device", s.device);
    r.integer("baud", s.baud, 1, 10'000'000);
    if (std::find(kPtuBauds.begin(), kPtuBauds.end(), s.baud) == kPtuBauds.end())
        r.fail(*node_of(r, "baud"), "baud",
               "expected one of the PTU-D48E's rates 600 1200 2400 4800 9600 19200 38400 57600 115200");
    if (r.find("request_paced")) {
        bool paced = true;
        r.boolean("request_paced", paced);
        s.request_paced = paced;
    }
    r.integer("poll_period_ms", s.poll_period_ms, 0, 1000);
    r.integer("query_timeout_ms", s.query_timeout_ms, 10, 60'000);
    r.integer("backoff_initial_ms", s.backoff_initial_ms, 1, 600'000);
    r.integer("backoff_max_ms", s.backoff_max_ms, 1, 3'600'000);
    check_backoff(r, s.backoff_initial_ms, s.backoff_max_ms);
    read_optional_number(r, "pan_acceleration_deg_s2", s.pan_acceleration_deg_s2, 0.1, 10'000.0);
    read_optional_number(r, "tilt_speed_deg_s", s.tilt_speed_deg_s, 0.1, 120.0);
}

void read_scan(TableReader& r, ScanSection& s) {
    read_enum(r, "pattern", {"continuous", "step"}, s.pattern);
    r.number("speed_deg_s", s.speed_deg_s, 0.1, 120.0);
    r.number("step_deg", s.step_deg, 0.01, 90.0);
    // Every scan at pan φ is paired with the one at φ + 180° (scan_followed), so the steps must
    // land on both: 180° a whole number of steps.
    const double steps_per_half = 180.0 / s.step_deg;
    if (std::abs(steps_per_half - std::round(steps_per_half)) > 1e-6)
        r.fail(*node_of(r, "step_deg"), "step_deg",
               "180 / step_deg must be a whole number (each step's opposite, +180 deg, is a step too), e.g. 0.25, 0.5, 1");
    r.integer("scans_per_step", s.scans_per_step, 1, 100);
    r.integer("step_settle_ms", s.step_settle_ms, 0, 10'000);
    read_enum(r, "start_mode", {"idle", "capture", "calibrate"}, s.start_mode);
}

void read_online_bias(TableReader& r, OnlineBiasSection& s) {
    r.boolean("enabled", s.enabled);
    r.number("k_sigma", s.k_sigma, 1.0, 10.0);
    r.number("drift_deg_per_hour", s.drift_deg_per_hour, 0.0, 10.0);
    r.number("cusum_slack", s.cusum_slack, 0.0, 5.0);
    r.number("cusum_threshold", s.cusum_threshold, 2.0, 100.0);
    r.number("apply_k_sigma", s.apply_k_sigma, 0.0, 10.0);
    r.number("deadband_deg", s.deadband_deg, 0.0, 1.0);
    r.number("max_step_deg", s.max_step_deg, 0.001, 10.0);
    r.number("max_sigma_deg", s.max_sigma_deg, 0.0001, 1.0);
    r.integer("min_pairs", s.min_pairs, 1, 10'000'000);
    r.number("mixed_sweep_t", s.mixed_sweep_t, 2.0, 100.0);
    // deadband_deg <= 1 < the default max_step_deg, so a conflict always involves max_step_deg.
    if (s.max_step_deg <= s.deadband_deg) {
        std::ostringstream os;
        os << "must exceed deadband_deg (" << s.deadband_deg << ")";
        r.fail(*node_of(r, "max_step_deg"), "max_step_deg", os.str());
    }
}

void read_vector3(TableReader& r, std::string_view key, std::array<double, 3>& out, double limit) {
    const toml::node* n = node_of(r, key);
    Eigen::Vector3d v(out[0], out[1], out[2]);
    r.vector<3>(key, v);
    if (n && (v.array().abs() > limit).any()) {
        std::ostringstream os;
        os << "each component must be within " << -limit << ".." << limit;
        r.fail(*n, key, os.str());
    }
    out = {v.x(), v.y(), v.z()};
}

void read_initial(TableReader& r, InitialInstallation& s) {
    r.number("alpha_deg", s.alpha_deg, -45.0, 45.0);
    r.number("gamma_deg", s.gamma_deg, -45.0, 45.0);
    r.number("psi_deg", s.psi_deg, -180.0, 180.0);
    r.number("tx_mm", s.tx_mm, -1000.0, 1000.0);
    r.number("ty_mm", s.ty_mm, -1000.0, 1000.0);
    r.number("tz_mm", s.tz_mm, -1000.0, 1000.0);
    r.number("drho_mm", s.drho_mm, -1000.0, 1000.0);
    r.number("dt_ms", s.dt_ms, -1000.0, 1000.0);
    read_vector3(r, "tilt_lever_arm_mm", s.tilt_lever_arm_mm, 1000.0);
    r.number("tilt_zero_error_deg", s.tilt_zero_error_deg, -45.0, 45.0);
    const toml::node* axis = node_of(r, "tilt_axis");
    read_vector3(r, "tilt_axis", s.tilt_axis, 1e6);
    const double norm = std::hypot(s.tilt_axis[0], s.tilt_axis[1], s.tilt_axis[2]);
    if (axis && norm < 1e-9) r.fail(*axis, "tilt_axis", "must not be the zero vector");
    for (double& c : s.tilt_axis) c /= norm;
}

/// An array of at most `max_count` numbers, each within min..max (an error names the element).
void read_number_list(TableReader& r, std::string_view key, std::vector<double>& out, double min, double max,
                      std::size_t max_count) {
    const toml::node* n = r.find(key);
    if (!n) return;
    const toml::array* a = n->as_array();
    if (!a) r.fail(*n, key, "expected an array of numbers");
    if (a->size() > max_count) r.fail(*n, key, "at most " + std::to_string(max_count) + " values");
    std::vector<double> values;
    for (const toml::node& e : *a) {
        std::optional<double> v;
        if (e.is_floating_point()) v = e.as_floating_point()->get();
        else if (e.is_integer()) v = static_cast<double>(e.as_integer()->get());
        if (!v) r.fail(e, key, "expected an array of numbers");
        if (!std::isfinite(*v) || *v < min || *v > max) {
            std::ostringstream os;
            os << "value " << *v << " is outside " << min << ".." << max;
            r.fail(e, key, os.str());
        }
        values.push_back(*v);
    }
    out = std::move(values);
}

void read_calibration(TableReader& r, std::string_view file, CalibrationSection& s) {
    read_enum(r, "pipeline", {"joint", "paper"}, s.pipeline);
    r.integer("sweeps", s.sweeps, 1, 10);
    read_number_list(r, "pan_speeds_deg_s", s.pan_speeds_deg_s, 0.1, 120.0, 10);
    r.number("timing_settle_wait_s", s.timing_settle_wait_s, 0.0, 3600.0);
    r.number("schedule_h", s.schedule_h, 0.0, 8760.0);
    read_enum(r, "run_at_start", {"never", "if_uncalibrated", "always"}, s.run_at_start);
    if (const toml::table* t = r.table("initial")) {
        TableReader initial(*t, "calibration.initial", file);
        read_initial(initial, s.initial);
        initial.reject_unknown();
    }
}

void read_absolute_directory(TableReader& r, std::string_view key, std::string& out) {
    r.string(key, out);
    if (!out.empty() && out.front() != '/')
        r.fail(*node_of(r, key), key, "must be an absolute path (or \"\")");
}

void read_control(TableReader& r, ControlSection& s) {
    if (const toml::node* n = r.find("socket")) {
        r.string("socket", s.socket);
        if (s.socket.empty() || s.socket.front() != '/') r.fail(*n, "socket", "must be an absolute path");
        if (s.socket.size() >= sizeof(sockaddr_un::sun_path))
            r.fail(*n, "socket",
                   "is longer than a Unix socket path may be (" + std::to_string(sizeof(sockaddr_un::sun_path) - 1) +
                       " bytes)");
    }
    if (const toml::node* n = r.find("socket_mode")) {
        const char* what = "expected an octal string such as \"0660\" (permission bits only, at most \"0777\")";
        if (!n->is_string()) r.fail(*n, "socket_mode", what);
        const std::string& m = n->as_string()->get();
        std::string digits = m;
        if (digits.size() == 4 && digits.front() == '0') digits.erase(0, 1);
        if (digits.size() != 3 || digits.find_first_not_of("01234567") != std::string::npos)
            r.fail(*n, "socket_mode", what);
        s.socket_mode = static_cast<unsigned>(std::stoul(digits, nullptr, 8));
    }
    r.boolean("allow_remote", s.allow_remote);
    if (const toml::node* n = r.find("tcp")) {
        std::string text;
        r.string("tcp", text);
        if (text.empty()) {
            s.tcp.reset();
        } else {
            auto parsed = parse_listen_address(text);
            if (!parsed) r.fail(*n, "tcp", parsed.error().message);
            s.tcp = *parsed;
            if (!s.tcp->is_loopback() && !s.allow_remote)
                r.fail(*n, "tcp",
                       "'" + s.tcp->host + "' is not a loopback address: anyone who reaches it steers the PTU; " +
                           "set allow_remote = true to permit it");
        }
    }
    r.integer("max_clients", s.max_clients, 1, 1024);
    r.integer("max_request_bytes", s.max_request_bytes, 64, 1 << 20);
    r.integer("client_queue_frames", s.client_queue_frames, 1, 100'000);
    r.integer("client_queue_bytes", s.client_queue_bytes, 64 << 10, std::int64_t{4} << 30);
}

void read_record(TableReader& r, RecordSection& s) {
    read_absolute_directory(r, "directory", s.directory);
    r.boolean("sweeps", s.sweeps);
    r.integer("keep", s.keep, 0, 1'000'000);
    if (s.sweeps && s.directory.empty())
        r.fail(*node_of(r, "sweeps"), "sweeps", "needs record.directory (where the sweep files go)");
}

void read_state(TableReader& r, StateSection& s) {
    read_absolute_directory(r, "directory", s.directory);
    r.integer("alpha_history", s.alpha_history, 0, 1'000'000);
}

DaemonConfig read_root(const toml::table& root, std::string_view file) {
    DaemonConfig cfg;
    TableReader top(root, "", file);
    const auto section = [&](std::string_view key, auto&& body) {
        if (const toml::table* t = top.table(key)) {
            TableReader r(*t, std::string(key), file);
            body(r);
            r.reject_unknown();
        }
    };
    section("lidar", [&](TableReader& r) { read_lidar(r, cfg.lidar); });
    section("ptu", [&](TableReader& r) { read_ptu(r, cfg.ptu); });
    section("scan", [&](TableReader& r) { read_scan(r, cfg.scan); });
    section("correction", [&](TableReader& r) {
        read_enum(r, "tilt_mode", {"tilt", "software"}, cfg.correction.tilt_mode);
    });
    section("online_bias", [&](TableReader& r) { read_online_bias(r, cfg.online_bias); });
    section("calibration", [&](TableReader& r) { read_calibration(r, file, cfg.calibration); });
    section("control", [&](TableReader& r) { read_control(r, cfg.control); });
    section("record", [&](TableReader& r) { read_record(r, cfg.record); });
    section("state", [&](TableReader& r) { read_state(r, cfg.state); });
    section("log", [&](TableReader& r) {
        read_enum(r, "level", {"trace", "debug", "info", "warn", "error", "critical", "off"}, cfg.log.level);
    });
    top.reject_unknown();
    return cfg;
}

std::string mode_string(unsigned mode) {
    char buf[8];
    std::snprintf(buf, sizeof buf, "%04o", mode & 0777u);
    return buf;
}

}  // namespace

std::string DeviceAddress::to_string() const {
    if (kind == Kind::serial) return path;
    return std::string(kTcpScheme) + text::host_port_string(host, port);
}

Result<DeviceAddress> parse_device_address(std::string_view text) {
    constexpr const char* expected = "expected a serial device path (/dev/...) or tcp://HOST:PORT";
    if (text.empty()) return r2d::fail(std::string("empty: ") + expected);
    if (text.substr(0, kTcpScheme.size()) == kTcpScheme) {
        const std::string_view rest = text.substr(kTcpScheme.size());
        if (rest.find('/') != std::string_view::npos) return r2d::fail("tcp://HOST:PORT takes no path");
        auto hp = text::parse_host_port(rest, 1);
        if (!hp) return r2d::fail("tcp://HOST:PORT: " + hp.error().message);
        const text::HostPort& h = *hp;
        if (!text::is_ipv4(h.host) && !text::is_ipv6(h.host) && !is_host_name(h.host))
            return r2d::fail("tcp://HOST:PORT: '" + h.host + "' is not a host name or an IP address");
        return DeviceAddress::tcp(h.host, h.port);
    }
    if (text.find("://") != std::string_view::npos) return r2d::fail(std::string("unknown scheme: ") + expected);
    if (text.front() != '/') return r2d::fail(std::string("a serial device must be an absolute path: ") + expected);
    return DeviceAddress::serial(std::string(text));
}

Result<ListenAddress> parse_listen_address(std::string_view text) {
    auto hp = text::parse_host_port(text, 0);
    if (!hp) return tl::unexpected(hp.error());
    const text::HostPort& h = *hp;
    if (h.host != "localhost" && !text::is_ipv4(h.host) && !text::is_ipv6(h.host))
        return r2d::fail("'" + h.host + "' is not an IP address (or localhost)");
    return ListenAddress{h.host, h.port};
}

std::string ListenAddress::to_string() const { return text::host_port_string(host, port); }

bool ListenAddress::is_loopback() const noexcept {
    if (host == "localhost") return true;
    in_addr a4{};
    if (inet_pton(AF_INET, host.c_str(), &a4) == 1) return (ntohl(a4.s_addr) >> 24) == 127;
    in6_addr a6{};
    if (inet_pton(AF_INET6, host.c_str(), &a6) == 1) return std::memcmp(&a6, &in6addr_loopback, sizeof a6) == 0;
    return false;
}

std::string_view to_string(ScanCommand v) noexcept { return v == ScanCommand::me ? "me" : "md"; }
std::string_view to_string(ScanPattern v) noexcept { return v == ScanPattern::continuous ? "continuous" : "step"; }
std::string_view to_string(StartMode v) noexcept {
    switch (v) {
        case StartMode::idle: return "idle";
        case StartMode::capture: return "capture";
        case StartMode::calibrate: return "calibrate";
    }
    return "?";
}
std::string_view to_string(TiltMode v) noexcept { return v == TiltMode::tilt ? "tilt" : "software"; }
std::string_view to_string(CalibrationPipeline v) noexcept { return v == CalibrationPipeline::joint ? "joint" : "paper"; }
std::string_view to_string(RunAtStart v) noexcept {
    switch (v) {
        case RunAtStart::never: return "never";
        case RunAtStart::if_uncalibrated: return "if_uncalibrated";
        case RunAtStart::always: return "always";
    }
    return "?";
}

calib::RigInstallation InitialInstallation::to_installation() const {
    constexpr double kRad = std::numbers::pi / 180.0;
    calib::RigInstallation rig;
    rig.alpha_rad = alpha_deg * kRad;
    rig.gamma_rad = gamma_deg * kRad;
    rig.psi_rad = psi_deg * kRad;
    rig.t_m = Eigen::Vector3d(tx_mm, ty_mm, tz_mm) / 1000.0;
    rig.range_offset_m = drho_mm / 1000.0;
    rig.latency_s = dt_ms / 1000.0;
    rig.tilt_lever_arm_m = Eigen::Vector3d(tilt_lever_arm_mm[0], tilt_lever_arm_mm[1], tilt_lever_arm_mm[2]) / 1000.0;
    rig.tilt_zero_error_rad = tilt_zero_error_deg * kRad;
    rig.tilt_axis = Eigen::Vector3d(tilt_axis[0], tilt_axis[1], tilt_axis[2]);
    return rig;
}

Result<DaemonConfig> parse_daemon_config(std::string_view text, std::string_view source_name) {
    return config::parse_toml<DaemonConfig>(text, source_name, read_root);
}

Result<DaemonConfig> load_daemon_config(const std::string& path) {
    return config::read_config_file(path).and_then([&](const std::string& text) { return parse_daemon_config(text, path); });
}

nlohmann::json to_json(const DaemonConfig& c) {
    using nlohmann::json;
    const auto optional = [](const auto& v) { return v ? json(*v) : json(nullptr); };
    const InitialInstallation& i = c.calibration.initial;
    return json{
        {"lidar",
         {{"device", c.lidar.device.to_string()},
          {"scan_command", to_string(c.lidar.scan_command)},
          {"stamp_at_rear", c.lidar.stamp_at_rear},
          {"clock_period_s", c.lidar.clock_period_s},
          {"stream_timeout_ms", c.lidar.stream_timeout_ms},
          {"request_timeout_ms", c.lidar.request_timeout_ms},
          {"backoff_initial_ms", c.lidar.backoff_initial_ms},
          {"backoff_max_ms", c.lidar.backoff_max_ms}}},
        {"ptu",
         {{"device", c.ptu.device.to_string()},
          {"baud", c.ptu.baud},
          {"request_paced", c.ptu.request_paced_effective()},
          {"poll_period_ms", c.ptu.poll_period_ms},
          {"query_timeout_ms", c.ptu.query_timeout_ms},
          {"backoff_initial_ms", c.ptu.backoff_initial_ms},
          {"backoff_max_ms", c.ptu.backoff_max_ms},
          {"pan_acceleration_deg_s2", optional(c.ptu.pan_acceleration_deg_s2)},
          {"tilt_speed_deg_s", optional(c.ptu.tilt_speed_deg_s)}}},
        {"scan",
         {{"pattern", to_string(c.scan.pattern)},
          {"speed_deg_s", c.scan.speed_deg_s},
          {"step_deg", c.scan.step_deg},
          {"scans_per_step", c.scan.scans_per_step},
          {"step_settle_ms", c.scan.step_settle_ms},
          {"start_mode", to_string(c.scan.start_mode)}}},
        {"correction", {{"tilt_mode", to_string(c.correction.tilt_mode)}}},
        {"online_bias",
         {{"enabled", c.online_bias.enabled},
          {"k_sigma", c.online_bias.k_sigma},
          {"drift_deg_per_hour", c.online_bias.drift_deg_per_hour},
          {"cusum_slack", c.online_bias.cusum_slack},
          {"cusum_threshold", c.online_bias.cusum_threshold},
          {"apply_k_sigma", c.online_bias.apply_k_sigma},
          {"deadband_deg", c.online_bias.deadband_deg},
          {"max_step_deg", c.online_bias.max_step_deg},
          {"max_sigma_deg", c.online_bias.max_sigma_deg},
          {"min_pairs", c.online_bias.min_pairs},
          {"mixed_sweep_t", c.online_bias.mixed_sweep_t}}},
        {"calibration",
         {{"pipeline", to_string(c.calibration.pipeline)},
          {"sweeps", c.calibration.sweeps},
          {"pan_speeds_deg_s", c.calibration.pan_speeds_deg_s},
          {"timing_settle_wait_s", c.calibration.timing_settle_wait_s},
          {"schedule_h", c.calibration.schedule_h},
          {"run_at_start", to_string(c.calibration.run_at_start)},
          {"initial",
           {{"alpha_deg", i.alpha_deg},
            {"gamma_deg", i.gamma_deg},
            {"psi_deg", i.psi_deg},
            {"tx_mm", i.tx_mm},
            {"ty_mm", i.ty_mm},
            {"tz_mm", i.tz_mm},
            {"drho_mm", i.drho_mm},
            {"dt_ms", i.dt_ms},
            {"tilt_lever_arm_mm", i.tilt_lever_arm_mm},
            {"tilt_zero_error_deg", i.tilt_zero_error_deg},
            {"tilt_axis", i.tilt_axis}}}}},
        {"control",
         {{"socket", c.control.socket},
          {"socket_mode", mode_string(c.control.socket_mode)},
          {"tcp", c.control.tcp ? c.control.tcp->to_string() : std::string()},
          {"allow_remote", c.control.allow_remote},
          {"max_clients", c.control.max_clients},
          {"max_request_bytes", c.control.max_request_bytes},
          {"client_queue_frames", c.control.client_queue_frames},
          {"client_queue_bytes", c.control.client_queue_bytes}}},
        {"record", {{"directory", c.record.directory}, {"sweeps", c.record.sweeps}, {"keep", c.record.keep}}},
        {"state", {{"directory", c.state.directory}, {"alpha_history", c.state.alpha_history}}},
        {"log", {{"level", log::to_string(c.log.level)}}},
    };
}

std::vector<std::string> changed_keys(const DaemonConfig& before, const DaemonConfig& after) {
    std::vector<std::string> keys;
    const auto walk = [&](const nlohmann::json& a, const nlohmann::json& b, const std::string& prefix, auto&& self) -> void {
        for (const auto& [key, value] : a.items()) {
            const nlohmann::json& other = b.at(key);
            if (value.is_object()) self(value, other, prefix + key + ".", self);
            else if (value != other) keys.push_back(prefix + key);
        }
    };
    walk(to_json(before), to_json(after), "", walk);
    return keys;
}

std::filesystem::path resolve_state_directory(const StateSection& state, const char* state_directory_env) {
    if (!state.directory.empty()) return state.directory;
    if (state_directory_env && *state_directory_env) {
        // systemd lists one path per StateDirectory= entry, separated by ':'.
        const std::string_view env(state_directory_env);
        const std::string_view first = env.substr(0, env.find(':'));
        if (!first.empty()) return std::filesystem::path(std::string(first));
    }
    return std::filesystem::path(std::string(kDefaultStateDirectory));
}

}  // namespace r2d::daemon
