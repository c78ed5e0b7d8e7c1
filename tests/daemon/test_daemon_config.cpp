// r2dlidard's configuration: the shipped files, the defaults, every enum, and bad inputs with
// the exact position and key of each error.
#include "r2d/daemon/config.hpp"

#include <catch2/catch.hpp>
#include <toml++/toml.h>

#include <fstream>
#include <numbers>
#include <sstream>

using namespace r2d::daemon;
using r2d::config::ConfigError;

namespace {

const DaemonConfig& config_of(const r2d::Result<DaemonConfig>& r) {
    if (!r) FAIL(r.error().message);
    return *r;
}
std::string error_of(const r2d::Result<DaemonConfig>& r) {
    REQUIRE_FALSE(r);
    return r.error().message;
}
DaemonConfig parse_ok(std::string_view text) { return config_of(parse_daemon_config(text, "f.toml")); }

std::string read_shipped_file(const std::string& path) {
    std::ifstream in(path);
    REQUIRE(in);
    std::ostringstream ss;
    ss << in.rdbuf();
    return ss.str();
}

/// The value of `Key=` in a systemd unit file (the first such line).
std::string unit_setting(const std::string& path, const std::string& key) {
    std::istringstream in(read_shipped_file(path));
    std::string line;
    while (std::getline(in, line))
        if (line.rfind(key + "=", 0) == 0) return line.substr(key.size() + 1);
    FAIL("no " << key << "= in " << path);
    return {};
}

/// A bad configuration and the exact error it must give.
struct ErrorRow {
    const char* text;
    const char* expected;
};

}  // namespace

TEST_CASE("the defaults suit the robot", "[daemon][config]") {
    const DaemonConfig c;
    CHECK(c.lidar.device.to_string() == "/dev/r2dlidard/lidar");
    CHECK(c.lidar.scan_command == ScanCommand::me);
    CHECK_FALSE(c.lidar.stamp_at_rear);
    CHECK(c.lidar.clock_period_s == 60.0);
    CHECK(c.lidar.stream_timeout_ms == 250);
    CHECK(c.lidar.request_timeout_ms == 1000);
    CHECK(c.lidar.backoff_initial_ms == 100);
    CHECK(c.lidar.backoff_max_ms == 5000);
    CHECK(c.ptu.device.to_string() == "/dev/r2dlidard/ptu");
    CHECK(c.ptu.baud == 9600);
    CHECK_FALSE(c.ptu.request_paced.has_value());
    CHECK(c.ptu.request_paced_effective());  // a serial line paces requests
    CHECK(c.ptu.poll_period_ms == 20);
    CHECK(c.ptu.query_timeout_ms == 1000);
    CHECK(c.ptu.backoff_initial_ms == 200);
    CHECK(c.ptu.backoff_max_ms == 5000);
    CHECK_FALSE(c.ptu.pan_acceleration_deg_s2.has_value());
    CHECK_FALSE(c.ptu.tilt_speed_deg_s.has_value());
    CHECK(c.scan.pattern == ScanPattern::continuous);
    CHECK(c.scan.speed_deg_s == 20.0);
    CHECK(c.scan.step_deg == 0.5);
    CHECK(c.scan.scans_per_step == 1);
    CHECK(c.scan.start_mode == StartMode::capture);
    CHECK(c.correction.tilt_mode == TiltMode::tilt);
    CHECK(c.online_bias.enabled);
    CHECK(c.online_bias.deadband_deg == 0.0);
    CHECK(c.online_bias.k_sigma == 3.0);
    CHECK(c.online_bias.drift_deg_per_hour == 0.01);
    CHECK(c.online_bias.cusum_slack == 0.5);
    CHECK(c.online_bias.cusum_threshold == 8.0);
    CHECK(c.online_bias.apply_k_sigma == 1.0);
    CHECK(c.online_bias.mixed_sweep_t == 5.0);
    CHECK(c.online_bias.max_step_deg == 2.0);
    CHECK(c.online_bias.max_sigma_deg == 0.05);
    CHECK(c.online_bias.min_pairs == 200);
    CHECK(c.calibration.pipeline == CalibrationPipeline::joint);
    CHECK(c.calibration.sweeps == 2);
    CHECK(c.calibration.pan_speeds_deg_s == std::vector<double>{20.0, 60.0});
    CHECK(c.calibration.timing_settle_wait_s == 120.0);
    CHECK(c.calibration.schedule_h == 0.0);
    CHECK(c.calibration.run_at_start == RunAtStart::if_uncalibrated);
    CHECK(c.control.socket == "/run/r2dlidard.sock");
    CHECK(c.control.socket_mode == 0660);
    CHECK_FALSE(c.control.tcp.has_value());
    CHECK_FALSE(c.control.allow_remote);
    CHECK(c.control.max_clients == 64);
    CHECK(c.control.max_request_bytes == 4096);
    CHECK(c.control.client_queue_frames == 64);
    CHECK(c.control.client_queue_bytes == 32 * 1024 * 1024);
    CHECK(c.record.directory.empty());
    CHECK_FALSE(c.record.sweeps);
    CHECK(c.record.keep == 100);
    CHECK(c.state.directory.empty());
    CHECK(c.state.alpha_history == 1000);
    CHECK(c.log.level == r2d::log::Level::info);

    // An empty file is the defaults.
    CHECK(to_json(parse_ok("")) == to_json(c));
}

TEST_CASE("the robot's shipped configuration spells out exactly the defaults", "[daemon][config]") {
    // The file is the documentation users read: every key present, every value the default.
    const std::string path = R2D_SOURCE_DIR "/config/r2dlidard.toml";
    const DaemonConfig c = config_of(load_daemon_config(path));
    CHECK(to_json(c).dump(2) == to_json(DaemonConfig{}).dump(2));

    // Every key of the schema appears in it (commented out where the key is optional without a
    // default value): the JSON's keys are the schema's.
    const std::string text = read_shipped_file(path);
    const nlohmann::json j = to_json(DaemonConfig{});
    const auto check_keys = [&](const nlohmann::json& table, const std::string& prefix, auto&& self) -> void {
        for (const auto& [key, value] : table.items()) {
            if (value.is_object()) {
                CHECK(text.find("[" + prefix + key + "]") != std::string::npos);
                self(value, prefix + key + ".", self);
            } else {
                INFO(prefix + key);
                const bool present = text.find("\n" + key + " = ") != std::string::npos ||
                                     text.find("\n# " + key + " = ") != std::string::npos;
                CHECK(present);
            }
        }
    };
    check_keys(j, "", check_keys);

    // The control socket is the one systemd/r2dlidard.socket creates, with its mode.
    const std::string socket_unit = R2D_SOURCE_DIR "/systemd/r2dlidard.socket";
    CHECK(unit_setting(socket_unit, "ListenStream") == c.control.socket);
    CHECK(std::stoul(unit_setting(socket_unit, "SocketMode"), nullptr, 8) == c.control.socket_mode);
}

TEST_CASE("docs/config.md documents every key", "[daemon][config]") {
    const std::string doc = read_shipped_file(R2D_SOURCE_DIR "/docs/config.md");
    const auto check_keys = [&](const nlohmann::json& table, const std::string& prefix, auto&& self) -> void {
        for (const auto& [key, value] : table.items()) {
            if (value.is_object()) {
                INFO(prefix + key);
                CHECK(doc.find("`[" + prefix + key + "]`") != std::string::npos);
                self(value, prefix + key + ".", self);
            } else {
                INFO(prefix + key);
                CHECK(doc.find("\n| `" + key + "` |") != std::string::npos);
            }
        }
    };
    check_keys(to_json(DaemonConfig{}), "", check_keys);
}

TEST_CASE("the simulator's shipped configuration points at r2dsim", "[daemon][config]") {
    const DaemonConfig c = config_of(load_daemon_config(R2D_SOURCE_DIR "/config/sim/r2dlidard-sim.toml"));
    REQUIRE(c.lidar.device.is_tcp());
    CHECK(c.lidar.device.host == "127.0.0.1");
    CHECK(c.lidar.device.port == 10940);  // r2dsim's --tcp default
    REQUIRE(c.ptu.device.is_tcp());
    CHECK_FALSE(c.ptu.request_paced_effective());
    CHECK(c.control.socket.rfind("/tmp/", 0) == 0);
    CHECK(c.state.directory.rfind("/tmp/", 0) == 0);
    CHECK(c.calibration.initial.alpha_deg == 0.0);

    // The PTU where rig.toml runs it, at its baud.
    const toml::table rig = toml::parse_file(R2D_SOURCE_DIR "/config/sim/rig.toml");
    CHECK(c.ptu.device.to_string() == "tcp://" + rig["ptu"]["tcp"].value_or(std::string()));
    CHECK(c.ptu.baud == rig["ptu"]["baud"].value_or(0));
}

TEST_CASE("every section and key is read", "[daemon][config]") {
    const DaemonConfig c = parse_ok(R"(
[lidar]
device = "tcp://lidar.local:10940"
scan_command = "md"
stamp_at_rear = true
clock_period_s = 0
stream_timeout_ms = 400
request_timeout_ms = 2000
backoff_initial_ms = 50
backoff_max_ms = 50
[ptu]
device = "/dev/ttyUSB3"
baud = 115200
request_paced = false
poll_period_ms = 0
query_timeout_ms = 500
backoff_initial_ms = 300
backoff_max_ms = 6000
pan_acceleration_deg_s2 = 150
tilt_speed_deg_s = 12.5
[scan]
pattern = "step"
speed_deg_s = 30
step_deg = 0.25
scans_per_step = 3
step_settle_ms = 250
start_mode = "idle"
[correction]
tilt_mode = "software"
[online_bias]
enabled = false
deadband_deg = 0.02
k_sigma = 2.5
drift_deg_per_hour = 0.05
cusum_slack = 0.25
cusum_threshold = 12
apply_k_sigma = 2
max_step_deg = 0.5
max_sigma_deg = 0.1
min_pairs = 50
mixed_sweep_t = 6
[calibration]
pipeline = "paper"
sweeps = 3
pan_speeds_deg_s = [15, 30.5, 45]
timing_settle_wait_s = 30
schedule_h = 12.5
run_at_start = "always"
[calibration.initial]
alpha_deg = 3.75
gamma_deg = 0.3
psi_deg = -1
tx_mm = 12
ty_mm = -7
tz_mm = 40
drho_mm = 8
dt_ms = 1.5
tilt_lever_arm_mm = [0, 0, 50]
tilt_zero_error_deg = 0.2
tilt_axis = [0, -2, 0]
[control]
socket = "/run/x/control.sock"
socket_mode = "660"
tcp = "[::1]:0"
allow_remote = false
max_clients = 3
max_request_bytes = 1000
client_queue_frames = 10
client_queue_bytes = 1048576
[record]
directory = "/var/lib/r2dlidard/sweeps"
sweeps = true
keep = 0
[state]
directory = "/srv/state"
alpha_history = 0
[log]
level = "debug"
)");
    CHECK(c.lidar.device.to_string() == "tcp://lidar.local:10940");
    CHECK(c.lidar.device.host == "lidar.local");
    CHECK(c.lidar.device.port == 10940);
    CHECK(c.lidar.scan_command == ScanCommand::md);
    CHECK(c.lidar.stamp_at_rear);
    CHECK(c.lidar.clock_period_s == 0.0);
    CHECK(c.lidar.stream_timeout_ms == 400);
    CHECK(c.lidar.request_timeout_ms == 2000);
    CHECK(c.lidar.backoff_initial_ms == 50);
    CHECK(c.lidar.backoff_max_ms == 50);
    CHECK_FALSE(c.ptu.device.is_tcp());
    CHECK(c.ptu.device.path == "/dev/ttyUSB3");
    CHECK(c.ptu.baud == 115200);
    CHECK(c.ptu.request_paced == std::optional<bool>(false));
    CHECK_FALSE(c.ptu.request_paced_effective());
    CHECK(c.ptu.poll_period_ms == 0);
    CHECK(c.ptu.query_timeout_ms == 500);
    CHECK(c.ptu.backoff_initial_ms == 300);
    CHECK(c.ptu.backoff_max_ms == 6000);
    CHECK(c.ptu.pan_acceleration_deg_s2 == std::optional<double>(150.0));
    CHECK(c.ptu.tilt_speed_deg_s == std::optional<double>(12.5));
    CHECK(c.scan.pattern == ScanPattern::step);
    CHECK(c.scan.speed_deg_s == 30.0);
    CHECK(c.scan.step_deg == 0.25);
    CHECK(c.scan.scans_per_step == 3);
    CHECK(c.scan.step_settle_ms == 250);
    CHECK(c.scan.start_mode == StartMode::idle);
    CHECK(c.correction.tilt_mode == TiltMode::software);
    CHECK_FALSE(c.online_bias.enabled);
    CHECK(c.online_bias.deadband_deg == 0.02);
    CHECK(c.online_bias.k_sigma == 2.5);
    CHECK(c.online_bias.drift_deg_per_hour == 0.05);
    CHECK(c.online_bias.cusum_slack == 0.25);
    CHECK(c.online_bias.cusum_threshold == 12.0);
    CHECK(c.online_bias.apply_k_sigma == 2.0);
    CHECK(c.online_bias.mixed_sweep_t == 6.0);
    CHECK(c.online_bias.max_step_deg == 0.5);
    CHECK(c.online_bias.max_sigma_deg == 0.1);
    CHECK(c.online_bias.min_pairs == 50);
    CHECK(c.calibration.pipeline == CalibrationPipeline::paper);
    CHECK(c.calibration.sweeps == 3);
    CHECK(c.calibration.pan_speeds_deg_s == std::vector<double>{15.0, 30.5, 45.0});
    CHECK(c.calibration.timing_settle_wait_s == 30.0);
    CHECK(c.calibration.schedule_h == 12.5);
    CHECK(c.calibration.run_at_start == RunAtStart::always);
    const InitialInstallation& i = c.calibration.initial;
    CHECK(i.alpha_deg == 3.75);
    CHECK(i.gamma_deg == 0.3);
    CHECK(i.psi_deg == -1.0);
    CHECK(i.tx_mm == 12.0);
    CHECK(i.ty_mm == -7.0);
    CHECK(i.tz_mm == 40.0);
    CHECK(i.drho_mm == 8.0);
    CHECK(i.dt_ms == 1.5);
    CHECK(i.tilt_lever_arm_mm == std::array<double, 3>{0.0, 0.0, 50.0});
    CHECK(i.tilt_zero_error_deg == 0.2);
    CHECK(i.tilt_axis == std::array<double, 3>{0.0, -1.0, 0.0});  // normalised
    CHECK(c.control.socket == "/run/x/control.sock");
    CHECK(c.control.socket_mode == 0660);
    REQUIRE(c.control.tcp.has_value());
    CHECK(c.control.tcp->host == "::1");
    CHECK(c.control.tcp->port == 0);
    CHECK(c.control.tcp->to_string() == "[::1]:0");
    CHECK(c.control.max_clients == 3);
    CHECK(c.control.max_request_bytes == 1000);
    CHECK(c.control.client_queue_frames == 10);
    CHECK(c.control.client_queue_bytes == 1048576);
    CHECK(c.record.directory == "/var/lib/r2dlidard/sweeps");
    CHECK(c.record.sweeps);
    CHECK(c.record.keep == 0);
    CHECK(c.state.directory == "/srv/state");
    CHECK(c.state.alpha_history == 0);
    CHECK(c.log.level == r2d::log::Level::debug);

    // The JSON carries the same values under the same names.
    const nlohmann::json j = to_json(c);
    CHECK(j["lidar"]["device"] == "tcp://lidar.local:10940");
    CHECK(j["ptu"]["request_paced"] == false);
    CHECK(j["ptu"]["tilt_speed_deg_s"] == 12.5);
    CHECK(j["scan"]["pattern"] == "step");
    CHECK(j["calibration"]["initial"]["tilt_lever_arm_mm"] == nlohmann::json::array({0.0, 0.0, 50.0}));
    CHECK(j["control"]["socket_mode"] == "0660");
    CHECK(j["control"]["tcp"] == "[::1]:0");
    CHECK(j["log"]["level"] == "debug");
    CHECK(to_json(DaemonConfig{})["ptu"]["pan_acceleration_deg_s2"].is_null());
    CHECK(to_json(DaemonConfig{})["control"]["tcp"] == "");
}

TEST_CASE("every enum value is accepted and named back", "[daemon][config]") {
    const auto value = [](const std::string& section, const std::string& key, const std::string& v) {
        const DaemonConfig c = parse_ok("[" + section + "]\n" + key + " = \"" + v + "\"\n");
        return to_json(c)[section][key].get<std::string>();
    };
    for (const char* v : {"me", "md"}) CHECK(value("lidar", "scan_command", v) == v);
    for (const char* v : {"continuous", "step"}) CHECK(value("scan", "pattern", v) == v);
    for (const char* v : {"idle", "capture", "calibrate"}) CHECK(value("scan", "start_mode", v) == v);
    for (const char* v : {"tilt", "software"}) CHECK(value("correction", "tilt_mode", v) == v);
    for (const char* v : {"joint", "paper"}) CHECK(value("calibration", "pipeline", v) == v);
    for (const char* v : {"never", "if_uncalibrated", "always"}) CHECK(value("calibration", "run_at_start", v) == v);
    for (const char* v : {"trace", "debug", "info", "warn", "error", "critical", "off"}) CHECK(value("log", "level", v) == v);

    CHECK(parse_ok("[scan]\nstart_mode = \"calibrate\"").scan.start_mode == StartMode::calibrate);
    CHECK(parse_ok("[calibration]\nrun_at_start = \"never\"").calibration.run_at_start == RunAtStart::never);
    CHECK(parse_ok("[log]\nlevel = \"off\"").log.level == r2d::log::Level::off);
    CHECK(parse_ok("[log]\nlevel = \"trace\"").log.level == r2d::log::Level::trace);
    for (const int baud : {600, 1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200})
        CHECK(parse_ok("[ptu]\nbaud = " + std::to_string(baud)).ptu.baud == baud);
}

TEST_CASE("request_paced follows the PTU's device unless given", "[daemon][config]") {
    CHECK(parse_ok("[ptu]\ndevice = \"/dev/ttyUSB0\"").ptu.request_paced_effective());
    CHECK_FALSE(parse_ok("[ptu]\ndevice = \"tcp://10.0.0.5:4000\"").ptu.request_paced_effective());
    CHECK(parse_ok("[ptu]\ndevice = \"tcp://10.0.0.5:4000\"\nrequest_paced = true").ptu.request_paced_effective());
    CHECK_FALSE(parse_ok("[ptu]\nrequest_paced = false").ptu.request_paced_effective());
}

TEST_CASE("device strings", "[daemon][config]") {
    const auto ok = [](std::string_view text) {
        auto r = parse_device_address(text);
        if (!r) FAIL(std::string(text) << ": " << r.error().message);
        return *r;
    };
    CHECK(ok("/dev/ttyACM0").path == "/dev/ttyACM0");
    CHECK_FALSE(ok("/dev/ttyACM0").is_tcp());
    const DeviceAddress v4 = ok("tcp://192.168.1.20:4001");
    CHECK((v4.is_tcp() && v4.host == "192.168.1.20" && v4.port == 4001));
    const DeviceAddress v6 = ok("tcp://[fe80::1]:65535");
    CHECK((v6.host == "fe80::1" && v6.port == 65535));
    CHECK(v6.to_string() == "tcp://[fe80::1]:65535");
    CHECK(ok("tcp://ptu-1.robot.lan:1").host == "ptu-1.robot.lan");

    const std::pair<const char*, const char*> bad[] = {
        {"", "empty: expected a serial device path (/dev/...) or tcp://HOST:PORT"},
        {"ttyUSB0", "a serial device must be an absolute path: expected a serial device path (/dev/...) or tcp://HOST:PORT"},
        {"udp://1.2.3.4:5", "unknown scheme: expected a serial device path (/dev/...) or tcp://HOST:PORT"},
        {"tcp://nohost", "tcp://HOST:PORT: no port: expected HOST:PORT"},
        {"tcp://:4000", "tcp://HOST:PORT: no host: expected HOST:PORT"},
        {"tcp://host:", "tcp://HOST:PORT: no port: expected HOST:PORT"},
        {"tcp://host:0", "tcp://HOST:PORT: port 0 is outside 1..65535"},
        {"tcp://host:65536", "tcp://HOST:PORT: port 65536 is outside 1..65535"},
        {"tcp://host:99999999999", "tcp://HOST:PORT: port '99999999999' is not a number 1..65535"},
        {"tcp://host:40a", "tcp://HOST:PORT: port '40a' is not a number 1..65535"},
        {"tcp://host:-1", "tcp://HOST:PORT: port '-1' is not a number 1..65535"},
        {"tcp://host:4000/x", "tcp://HOST:PORT takes no path"},
        {"tcp://::1:4000", "tcp://HOST:PORT: an IPv6 address must be in brackets, e.g. [::1]:PORT"},
        {"tcp://[::1:4000", "tcp://HOST:PORT: an IPv6 address lacks its closing ']'"},
        {"tcp://[1.2.3.4]:4000", "tcp://HOST:PORT: '1.2.3.4' is not an IPv6 address"},
        {"tcp://[::1]4000", "tcp://HOST:PORT: no port: expected [ADDRESS]:PORT"},
        {"tcp://bad_host:4000", "tcp://HOST:PORT: 'bad_host' is not a host name or an IP address"},
        {"tcp://-x.lan:4000", "tcp://HOST:PORT: '-x.lan' is not a host name or an IP address"},
        {"tcp://a..b:4000", "tcp://HOST:PORT: 'a..b' is not a host name or an IP address"},
    };
    for (const auto& [text, what] : bad) {
        INFO(text);
        const auto r = parse_device_address(text);
        REQUIRE_FALSE(r);
        CHECK(r.error().message == what);
    }
}

TEST_CASE("bad values name the file, line, column and key", "[daemon][config]") {
    const ErrorRow rows[] = {
        // Syntax (toml++'s own message after the position).
        {"[lidar\n", "f.toml:1:7: "},
        // Wrong types.
        {"[lidar]\ndevice = 5\n", "f.toml:2:10: key 'lidar.device': expected a string"},
        {"[lidar]\nstamp_at_rear = \"no\"\n", "f.toml:2:17: key 'lidar.stamp_at_rear': expected true or false"},
        {"[lidar]\nstream_timeout_ms = 2.5\n", "f.toml:2:21: key 'lidar.stream_timeout_ms': expected an integer"},
        {"[scan]\nspeed_deg_s = \"fast\"\n", "f.toml:2:15: key 'scan.speed_deg_s': expected a number"},
        {"lidar = 3\n", "f.toml:1:9: key 'lidar': expected a table"},
        {"[calibration]\ninitial = 1\n", "f.toml:2:11: key 'calibration.initial': expected a table"},
        {"[calibration.initial]\ntilt_axis = [0, 1]\n",
         "f.toml:2:13: key 'calibration.initial.tilt_axis': expected an array of 3 numbers"},
        // Out of range.
        {"[lidar]\nstream_timeout_ms = 10\n", "f.toml:2:21: key 'lidar.stream_timeout_ms': value 10 is outside 50..60000"},
        {"[lidar]\nclock_period_s = 0.5\n",
         "f.toml:2:18: key 'lidar.clock_period_s': must be 0 (never) or at least 1 s: each re-estimation pauses the stream"},
        {"[lidar]\nclock_period_s = -1\n", "f.toml:2:18: key 'lidar.clock_period_s': value -1 is outside 0..86400"},
        {"[ptu]\nbaud = 9601\n",
         "f.toml:2:8: key 'ptu.baud': expected one of the PTU-D48E's rates 600 1200 2400 4800 9600 19200 38400 57600 115200"},
        {"[ptu]\ntilt_speed_deg_s = 0\n", "f.toml:2:20: key 'ptu.tilt_speed_deg_s': value 0 is outside 0.1..120"},
        {"[ptu]\npan_acceleration_deg_s2 = nan\n",
         "f.toml:2:27: key 'ptu.pan_acceleration_deg_s2': value nan is outside 0.1..10000"},
        {"[scan]\nspeed_deg_s = 0\n", "f.toml:2:15: key 'scan.speed_deg_s': value 0 is outside 0.1..120"},
        {"[scan]\nspeed_deg_s = inf\n", "f.toml:2:15: key 'scan.speed_deg_s': value inf is outside 0.1..120"},
        {"[scan]\nscans_per_step = 0\n", "f.toml:2:18: key 'scan.scans_per_step': value 0 is outside 1..100"},
        {"[calibration]\nsweeps = 11\n", "f.toml:2:10: key 'calibration.sweeps': value 11 is outside 1..10"},
        {"[calibration]\ntiming_settle_wait_s = -1\n",
         "f.toml:2:24: key 'calibration.timing_settle_wait_s': value -1 is outside 0..3600"},
        {"[calibration]\npan_speeds_deg_s = [20, 0]\n",
         "f.toml:2:25: key 'calibration.pan_speeds_deg_s': value 0 is outside 0.1..120"},
        {"[calibration]\npan_speeds_deg_s = [20, \"fast\"]\n",
         "f.toml:2:25: key 'calibration.pan_speeds_deg_s': expected an array of numbers"},
        {"[calibration]\npan_speeds_deg_s = 20\n",
         "f.toml:2:20: key 'calibration.pan_speeds_deg_s': expected an array of numbers"},
        {"[calibration]\npan_speeds_deg_s = [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11]\n",
         "f.toml:2:20: key 'calibration.pan_speeds_deg_s': at most 10 values"},
        {"[calibration]\nschedule_h = -2\n", "f.toml:2:14: key 'calibration.schedule_h': value -2 is outside 0..8760"},
        {"[calibration.initial]\nalpha_deg = 50\n",
         "f.toml:2:13: key 'calibration.initial.alpha_deg': value 50 is outside -45..45"},
        {"[calibration.initial]\ntilt_lever_arm_mm = [0, 2000, 0]\n",
         "f.toml:2:21: key 'calibration.initial.tilt_lever_arm_mm': each component must be within -1000..1000"},
        {"[calibration.initial]\ntilt_axis = [0, 0, 0]\n",
         "f.toml:2:13: key 'calibration.initial.tilt_axis': must not be the zero vector"},
        {"[control]\nmax_clients = 0\n", "f.toml:2:15: key 'control.max_clients': value 0 is outside 1..1024"},
        {"[control]\nclient_queue_bytes = 1000\n",
         "f.toml:2:22: key 'control.client_queue_bytes': value 1000 is outside 65536..4294967296"},
        {"[state]\nalpha_history = -1\n", "f.toml:2:17: key 'state.alpha_history': value -1 is outside 0..1000000"},
        // Bad enum strings.
        {"[lidar]\nscan_command = \"ms\"\n", "f.toml:2:16: key 'lidar.scan_command': expected one of \"me\" \"md\""},
        {"[scan]\npattern = \"spiral\"\n", "f.toml:2:11: key 'scan.pattern': expected one of \"continuous\" \"step\""},
        {"[scan]\nstart_mode = 1\n",
         "f.toml:2:14: key 'scan.start_mode': expected one of \"idle\" \"capture\" \"calibrate\""},
        {"[correction]\ntilt_mode = \"Tilt\"\n",
         "f.toml:2:13: key 'correction.tilt_mode': expected one of \"tilt\" \"software\""},
        {"[calibration]\npipeline = \"alismail\"\n",
         "f.toml:2:12: key 'calibration.pipeline': expected one of \"joint\" \"paper\""},
        {"[calibration]\nrun_at_start = \"sometimes\"\n",
         "f.toml:2:16: key 'calibration.run_at_start': expected one of \"never\" \"if_uncalibrated\" \"always\""},
        {"[log]\nlevel = \"warning\"\n",
         "f.toml:2:9: key 'log.level': expected one of \"trace\" \"debug\" \"info\" \"warn\" \"error\" \"critical\" \"off\""},
        // Malformed device strings, with the position of the value.
        {"[lidar]\ndevice = \"tcp://nohost\"\n", "f.toml:2:10: key 'lidar.device': tcp://HOST:PORT: no port: expected HOST:PORT"},
        {"\n[ptu]\n  device = \"tcp://127.0.0.1:70000\"\n",
         "f.toml:3:12: key 'ptu.device': tcp://HOST:PORT: port 70000 is outside 1..65535"},
        {"[ptu]\ndevice = \"dev/ttyUSB0\"\n",
         "f.toml:2:10: key 'ptu.device': a serial device must be an absolute path: expected a serial device path (/dev/...) or "
         "tcp://HOST:PORT"},
        {"[lidar]\ndevice = \"/dev/tty\\u0001\"\n", "f.toml:2:10: key 'lidar.device': only printable ASCII is allowed"},
        // The control socket.
        {"[control]\nsocket_mode = \"0668\"\n",
         "f.toml:2:15: key 'control.socket_mode': expected an octal string such as \"0660\" (permission bits only, at most "
         "\"0777\")"},
        {"[control]\nsocket_mode = \"4660\"\n",
         "f.toml:2:15: key 'control.socket_mode': expected an octal string such as \"0660\" (permission bits only, at most "
         "\"0777\")"},
        {"[control]\nsocket_mode = 0o660\n",
         "f.toml:2:15: key 'control.socket_mode': expected an octal string such as \"0660\" (permission bits only, at most "
         "\"0777\")"},
        {"[control]\nsocket = \"r2dlidard.sock\"\n", "f.toml:2:10: key 'control.socket': must be an absolute path"},
        {"[control]\nsocket = \"\"\n", "f.toml:2:10: key 'control.socket': must be an absolute path"},
        {"[control]\ntcp = \"0.0.0.0:9000\"\n",
         "f.toml:2:7: key 'control.tcp': '0.0.0.0' is not a loopback address: anyone who reaches it steers the PTU; set "
         "allow_remote = true to permit it"},
        {"[control]\ntcp = \"localhost\"\n", "f.toml:2:7: key 'control.tcp': no port: expected HOST:PORT"},
        {"[control]\ntcp = \"robot.lan:9000\"\nallow_remote = true\n",
         "f.toml:2:7: key 'control.tcp': 'robot.lan' is not an IP address (or localhost)"},
        // Directories.
        {"[state]\ndirectory = \"state\"\n", "f.toml:2:13: key 'state.directory': must be an absolute path (or \"\")"},
        {"[record]\ndirectory = \"./rec\"\n", "f.toml:2:13: key 'record.directory': must be an absolute path (or \"\")"},
    };
    for (const ErrorRow& row : rows) {
        INFO(row.text);
        const std::string message = error_of(parse_daemon_config(row.text, "f.toml"));
        if (std::string_view(row.expected).back() == ' ') CHECK_THAT(message, Catch::StartsWith(row.expected));
        else CHECK(message == row.expected);
    }
}

TEST_CASE("a socket path longer than sun_path is refused", "[daemon][config]") {
    const std::string path = "/run/" + std::string(110, 'x') + ".sock";
    const std::string message = error_of(parse_daemon_config("[control]\nsocket = \"" + path + "\"\n", "f.toml"));
    CHECK_THAT(message, Catch::StartsWith("f.toml:2:10: key 'control.socket': is longer than a Unix socket path may be"));
    CHECK(parse_ok("[control]\nsocket = \"/" + std::string(106, 'x') + "\"\n").control.socket.size() == 107);
}

TEST_CASE("cross-field checks", "[daemon][config]") {
    const ErrorRow rows[] = {
        {"[lidar]\nbackoff_initial_ms = 6000\n",
         "f.toml:2:22: key 'lidar.backoff_initial_ms': must not exceed backoff_max_ms (5000)"},
        {"[lidar]\nbackoff_max_ms = 50\n", "f.toml:2:18: key 'lidar.backoff_max_ms': must not be below backoff_initial_ms (100)"},
        {"[ptu]\nbackoff_max_ms = 100\nbackoff_initial_ms = 150\n",
         "f.toml:3:22: key 'ptu.backoff_initial_ms': must not exceed backoff_max_ms (100)"},
        {"[scan]\nstep_deg = 0.7\n",
         "f.toml:2:12: key 'scan.step_deg': 180 / step_deg must be a whole number (each step's opposite, +180 deg, is a "
         "step too), e.g. 0.25, 0.5, 1"},
        {"[scan]\npattern = \"continuous\"\nstep_deg = 0.33\n",
         "f.toml:3:12: key 'scan.step_deg': 180 / step_deg must be a whole number (each step's opposite, +180 deg, is a "
         "step too), e.g. 0.25, 0.5, 1"},
        {"[online_bias]\ndeadband_deg = 0.01\nmax_step_deg = 0.01\n",
         "f.toml:3:16: key 'online_bias.max_step_deg': must exceed deadband_deg (0.01)"},
        {"[online_bias]\ndeadband_deg = 0.5\nmax_step_deg = 0.5\n",
         "f.toml:3:16: key 'online_bias.max_step_deg': must exceed deadband_deg (0.5)"},
        {"[online_bias]\nmax_step_deg = 0.5\ndeadband_deg = 0.5\n",
         "f.toml:2:16: key 'online_bias.max_step_deg': must exceed deadband_deg (0.5)"},
        {"[record]\nsweeps = true\n", "f.toml:2:10: key 'record.sweeps': needs record.directory (where the sweep files go)"},
    };
    for (const ErrorRow& row : rows) {
        INFO(row.text);
        CHECK(error_of(parse_daemon_config(row.text, "f.toml")) == row.expected);
    }
    // The steps that divide 180° are fine, also where binary fractions are not exact.
    for (const double step : {0.1, 0.2, 0.3, 0.45, 0.5, 1.0, 1.5, 7.5, 90.0}) {
        INFO(step);
        CHECK(parse_ok("[scan]\nstep_deg = " + std::to_string(step)).scan.step_deg == Approx(step));
    }
    // Equal backoffs, and a loopback or explicitly allowed remote listener, are fine.
    CHECK(parse_ok("[lidar]\nbackoff_initial_ms = 5000\n").lidar.backoff_initial_ms == 5000);
    CHECK(parse_ok("[control]\ntcp = \"127.0.0.2:9000\"").control.tcp->is_loopback());
    CHECK(parse_ok("[control]\ntcp = \"localhost:9000\"").control.tcp->is_loopback());
    CHECK(parse_ok("[control]\ntcp = \"[::1]:9000\"").control.tcp->is_loopback());
    const DaemonConfig remote = parse_ok("[control]\ntcp = \"0.0.0.0:9000\"\nallow_remote = true\n");
    REQUIRE(remote.control.tcp.has_value());
    CHECK_FALSE(remote.control.tcp->is_loopback());
    CHECK(remote.control.tcp->port == 9000);
    // allow_remote may come after tcp in the file.
    CHECK(parse_ok("[control]\nallow_remote = true\ntcp = \"[2001:db8::1]:9000\"").control.tcp->host == "2001:db8::1");
    CHECK_FALSE(parse_ok("[control]\ntcp = \"\"").control.tcp.has_value());
}

TEST_CASE("unknown keys and sections are errors", "[daemon][config]") {
    const ErrorRow rows[] = {
        {"[lidar]\ndevice = \"/dev/x\"\nbaud = 115200\n", "f.toml:3:1: key 'lidar.baud': unknown key"},
        {"[lidar]\n\n[lidr]\nx = 1\n", "f.toml:3:2: key 'lidr': unknown key"},
        {"top_level = 1\n", "f.toml:1:1: key 'top_level': unknown key"},
        {"[calibration.initial]\nalpha = 3.75\n", "f.toml:2:1: key 'calibration.initial.alpha': unknown key"},
        {"[calibration.extra]\nx = 1\n", "f.toml:1:14: key 'calibration.extra': unknown key"},
        {"[ptu]\nrequest_paced = true\nrequest_pace = true\n", "f.toml:3:1: key 'ptu.request_pace': unknown key"},
        {"[control]\nsocket = \"/run/a.sock\"\nsock = \"/run/b.sock\"\n", "f.toml:3:1: key 'control.sock': unknown key"},
    };
    for (const ErrorRow& row : rows) {
        INFO(row.text);
        CHECK(error_of(parse_daemon_config(row.text, "f.toml")) == row.expected);
    }
}

TEST_CASE("a missing file is an error naming it", "[daemon][config]") {
    CHECK(error_of(load_daemon_config("/nonexistent/r2dlidard.toml")) == "/nonexistent/r2dlidard.toml: cannot open the file");
}

TEST_CASE("the initial installation converts to SI", "[daemon][config]") {
    const DaemonConfig c = parse_ok(R"(
[calibration.initial]
alpha_deg = 3.75
gamma_deg = -0.3
psi_deg = 90
tx_mm = 12
ty_mm = -7
tz_mm = 40
drho_mm = 8
dt_ms = 2
tilt_lever_arm_mm = [1, 2, 3]
tilt_zero_error_deg = 0.5
tilt_axis = [3, 4, 0]
)");
    const r2d::calib::RigInstallation rig = c.calibration.initial.to_installation();
    constexpr double kRad = std::numbers::pi / 180.0;
    CHECK(rig.alpha_rad == Approx(3.75 * kRad));
    CHECK(rig.gamma_rad == Approx(-0.3 * kRad));
    CHECK(rig.psi_rad == Approx(std::numbers::pi / 2));
    CHECK(rig.t_m.isApprox(Eigen::Vector3d(0.012, -0.007, 0.040)));
    CHECK(rig.range_offset_m == Approx(0.008));
    CHECK(rig.latency_s == Approx(0.002));
    CHECK(rig.tilt_lever_arm_m.isApprox(Eigen::Vector3d(0.001, 0.002, 0.003)));
    CHECK(rig.tilt_zero_error_rad == Approx(0.5 * kRad));
    CHECK(rig.tilt_axis.isApprox(Eigen::Vector3d(0.6, 0.8, 0.0)));

    // The defaults are the ideal rig of calib/.
    const r2d::calib::RigInstallation ideal = InitialInstallation{}.to_installation();
    const r2d::calib::RigInstallation reference;
    CHECK(ideal.alpha_rad == reference.alpha_rad);
    CHECK(ideal.t_m == reference.t_m);
    CHECK(ideal.tilt_axis == reference.tilt_axis);
}

TEST_CASE("the state directory: configured, then $STATE_DIRECTORY, then /var/lib/r2dlidard", "[daemon][config]") {
    StateSection s;
    CHECK(resolve_state_directory(s, nullptr) == "/var/lib/r2dlidard");
    CHECK(resolve_state_directory(s, "") == "/var/lib/r2dlidard");
    CHECK(resolve_state_directory(s, "/var/lib/r2dlidard-test") == "/var/lib/r2dlidard-test");
    CHECK(resolve_state_directory(s, "/var/lib/a:/var/lib/b") == "/var/lib/a");
    s.directory = "/srv/r2d";
    CHECK(resolve_state_directory(s, "/var/lib/a") == "/srv/r2d");
}

TEST_CASE("changed_keys names what a reload changes", "[daemon][config]") {
    const DaemonConfig a;
    CHECK(changed_keys(a, a).empty());
    const DaemonConfig b = parse_ok(R"(
[lidar]
device = "tcp://127.0.0.1:10940"
[calibration.initial]
alpha_deg = 1
[log]
level = "debug"
)");
    // The PTU's effective request_paced is unchanged (its device did not change).
    CHECK(changed_keys(a, b) == std::vector<std::string>{"calibration.initial.alpha_deg", "lidar.device", "log.level"});
    CHECK(changed_keys(b, a) == changed_keys(a, b));
    const DaemonConfig c = parse_ok("[ptu]\ndevice = \"tcp://127.0.0.1:4000\"\n");
    CHECK(changed_keys(a, c) == std::vector<std::string>{"ptu.device", "ptu.request_paced"});
}
