// The protocol against the real r2dlidard process (docs/protocol.md): the refusals only the
// daemon's own backend produces, and a fuzz that must neither crash it nor leak a connection.
//   1. Without devices (paths that do not exist): the daemon is up and answers; PTU requests are
//      refused (not ready); CALIBRATE cancel with nothing running, a second CALIBRATE start or
//      MODE calibrate while one is in progress are refused naming the field; the CALIBRATE
//      progress and cancelled events; the configured line cap and client limit.
//   2. On r2dsim's rig (PTU ready, no sweep needed): PTU goto beyond the unit's limits, PTU goto
//      while the scheduler owns the pan, MODE with a pan speed above the unit's maximum.
//   3. The fuzz, on r2dsim's rig in capture: concurrent connections sending random bytes, random
//      JSON, valid requests of every class with random members (some really move the PTU or start
//      a calibration), truncated and over-long lines, NUL bytes and invalid UTF-8, closing
//      mid-line or mid-reply. Afterwards the process is alive and answers, its open fds are what
//      they were before, and the server counts one client.
#include "r2dlidard_harness.hpp"

#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>

#include <sys/socket.h>

#include <cstdlib>
#include <filesystem>
#include <mutex>
#include <random>
#include <set>

using namespace std::chrono_literals;
using nlohmann::json;
using r2d::client::ClientError;
using r2d::client::Connection;
using r2d::client::Message;
using r2d::test::NotifyCollector;
using r2d::test::NotifySocket;
using r2d::test::TempDir;

namespace {

constexpr auto kReadLimit = 10s;  // bounds a hang only
constexpr int kMaxRequestBytes = 1024;
constexpr int kMaxClients = 48;
const std::string kInProgress = "a calibration is already in progress (CALIBRATE cancel stops it)";

/// Whether a message is the answer to a request rather than something pushed (the classes
/// overlap: a pushed STATUS has no "client", a CALIBRATE event has a state of its own or a
/// reason).
bool is_answer(const Message& m) {
    if (m.cls == "CLOUD" || m.cls == "DROPPED" || m.cls == "SWEEP" || m.cls == "BIAS" || m.cls == "DEVICE") return false;
    if (m.cls == "STATUS") return m.json.contains("client");
    if (m.cls == "CALIBRATE") {
        const std::string state = m.json.value("state", "");
        return state == "started" || state == "running" || state == "idle" || (state == "cancelled" && !m.json.contains("reason"));
    }
    return true;
}

/// Where `j` has a null ("" when nowhere): the protocol has none, an undefined value is left out.
std::string first_null(const json& j, const std::string& path = "") {
    if (j.is_null()) return path.empty() ? "(the message)" : path;
    if (j.is_object()) {
        for (const auto& [key, value] : j.items())
            if (std::string p = first_null(value, path + "." + key); !p.empty()) return p;
    } else if (j.is_array()) {
        for (std::size_t i = 0; i < j.size(); ++i)
            if (std::string p = first_null(j[i], path + "[" + std::to_string(i) + "]"); !p.empty()) return p;
    }
    return {};
}

/// Sends one line and returns its answer; what was pushed before it goes to `pushed`. Neither
/// may carry a null.
Message ask(Connection& c, const std::string& line, std::vector<Message>* pushed = nullptr) {
    c.send_raw(line + "\n");
    for (;;) {
        Message m = c.read(kReadLimit);
        INFO(m.json.dump());
        CHECK(first_null(m.json).empty());
        if (is_answer(m)) return m;
        if (pushed) pushed->push_back(std::move(m));
    }
}

/// The first pushed CALIBRATE event with `state`, from `pushed` or else read next.
Message calibrate_event(Connection& c, std::vector<Message>& pushed, const std::string& state) {
    for (auto it = pushed.begin(); it != pushed.end(); ++it) {
        if (it->cls == "CALIBRATE" && it->json.value("state", "") == state) {
            Message m = std::move(*it);
            pushed.erase(pushed.begin(), it + 1);
            return m;
        }
    }
    pushed.clear();
    return r2d::test::wait_for(c, kReadLimit, [&](const Message& e) { return e.cls == "CALIBRATE" && e.json.value("state", "") == state; });
}

void check_error(const Message& m, const std::string& request, const std::string& field, const std::string& reason_start) {
    INFO(m.json.dump());
    REQUIRE(m.cls == "ERROR");
    CHECK(m.json.value("request", std::string()) == request);
    CHECK(m.json.contains("field") == !field.empty());
    CHECK(m.json.value("field", std::string()) == field);
    CHECK(m.json.value("reason", std::string()).rfind(reason_start, 0) == 0);
}

/// r2dlidard on a configuration written to `dir`, READY=1 awaited, one client connected.
class Daemon {
public:
    Daemon(const TempDir& dir, const std::string& lidar_device, const std::string& ptu_device,
           const std::string& start_mode, double speed_deg_s)
        : socket_((dir / "r2dlidard.sock").string()), manager_(dir / "notify.sock") {
        const std::string config_path = (dir / "r2dlidard.toml").string();
        std::ostringstream cfg;
        cfg << "[lidar]\ndevice = \"" << lidar_device << "\"\n"
            << "[ptu]\ndevice = \"" << ptu_device << "\"\n"
            << "[scan]\nspeed_deg_s = " << std::to_string(speed_deg_s) << "\nstart_mode = \"" << start_mode << "\"\n"
            << "[calibration]\nsweeps = 1\nrun_at_start = \"never\"\n"
            << "[control]\nsocket = \"" << socket_ << "\"\nmax_request_bytes = " << kMaxRequestBytes
            << "\nmax_clients = " << kMaxClients << "\n"
            << "[state]\ndirectory = \"" << (dir / "state").string() << "\"\n";
        r2d::test::write_plain_file(config_path, cfg.str());
        REQUIRE(manager_.ok());
        process_ = r2d::test::start_daemon(R2DLIDARD_PATH, config_path, manager_);
        notifications_ = std::make_unique<NotifyCollector>(manager_);
        REQUIRE(notifications_->wait_for("READY=1", 1, 20s));
        client_.emplace(connect());
    }

    [[nodiscard]] Connection connect() const { return Connection::connect_unix(socket_, kReadLimit); }
    Connection& client() { return *client_; }
    r2d::test_support::ChildProcess& process() { return *process_; }

    /// The device entry named `name` in a DEVICES answer.
    json device(const std::string& name) {
        const Message m = ask(*client_, R"({"class":"DEVICES"})");
        REQUIRE(m.cls == "DEVICES");
        for (const json& d : m.json.at("devices"))
            if (d.value("name", "") == name) return d;
        FAIL("no device named " << name << " in " << m.json.dump());
        return {};
    }

    /// Polls DEVICES until the PTU is ready and has reported its unit (limits, resolutions).
    json wait_ptu_ready(std::chrono::milliseconds limit = 20s) {
        const auto end = std::chrono::steady_clock::now() + limit;
        for (;;) {
            const json ptu = device("ptu");
            if (ptu.value("state", "") == "ready" && ptu.contains("unit")) return ptu;
            if (std::chrono::steady_clock::now() > end) FAIL("the PTU is not ready: " << ptu.dump());
            std::this_thread::sleep_for(100ms);
        }
    }

private:
    std::string socket_;
    NotifySocket manager_;
    std::unique_ptr<r2d::test_support::ChildProcess> process_;
    std::unique_ptr<NotifyCollector> notifications_;
    std::optional<Connection> client_;
};

std::size_t open_fds(pid_t pid) {
    std::error_code ec;
    std::size_t n = 0;
    for (auto it = std::filesystem::directory_iterator("/proc/" + std::to_string(pid) + "/fd", ec);
         !ec && it != std::filesystem::directory_iterator(); it.increment(ec))
        ++n;
    return n;
}

}  // namespace

TEST_CASE("r2dlidard without devices answers, and refuses what needs a device or a free calibrator", "[daemon][protocol]") {
    TempDir dir;
    Daemon d(dir, (dir / "no-lidar").string(), (dir / "no-ptu").string(), "idle", 20.0);
    Connection& c = d.client();
    CHECK(c.version().at("proto_major") == r2d::client::proto_major);
    CHECK(c.version().at("proto_minor") == r2d::client::proto_minor);

    // DEVICES: both, by name, neither there.
    for (const char* name : {"lidar", "ptu"}) {
        const json dev = d.device(name);
        INFO(dev.dump());
        const std::set<std::string> absent_states = {"absent", "opening", "identifying", "backoff"};
        CHECK(absent_states.count(dev.value("state", "")) == 1);
        CHECK(dev.contains("path"));
    }
    const Message status = ask(c, R"({"class":"STATUS","id":"s"})");
    REQUIRE(status.cls == "STATUS");
    CHECK(status.json.at("mode") == "idle");
    CHECK(status.json.at("server").at("clients") == 1);
    const Message config = ask(c, R"({"class":"CONFIG"})");
    REQUIRE(config.cls == "CONFIG");
    CHECK(config.json.at("config").at("control").at("max_request_bytes") == kMaxRequestBytes);

    // The PTU is not there: every PTU request is refused, naming no field.
    check_error(ask(c, R"({"class":"PTU","action":"goto","pan_deg":10})"), "PTU", "", "the PTU is not ready (");
    check_error(ask(c, R"({"class":"PTU","action":"halt","id":4})"), "PTU", "", "the PTU is not ready (");

    // CALIBRATE: nothing to cancel; a start waits for sweeps that cannot come; a second start,
    // or MODE calibrate (alone or with a speed), is refused and leaves the run alone.
    check_error(ask(c, R"({"class":"CALIBRATE","action":"cancel"})"), "CALIBRATE", "action", "no calibration is in progress");
    Message m = ask(c, R"({"class":"CALIBRATE","action":"query"})");
    REQUIRE(m.cls == "CALIBRATE");
    CHECK(m.json.at("state") == "idle");
    REQUIRE(ask(c, R"({"class":"WATCH","events":true})").cls == "WATCH");
    std::vector<Message> pushed;  // the events arrive before the answer of the request that made them
    m = ask(c, R"({"class":"CALIBRATE","action":"start","sweeps":3})", &pushed);
    REQUIRE(m.cls == "CALIBRATE");
    CHECK(m.json.at("state") == "started");
    CHECK(m.json.at("sweeps") == 3);
    const Message progress = calibrate_event(c, pushed, "progress");
    CHECK(progress.json.at("stage") == "sweep");
    CHECK(progress.json.at("sweep") == 0);
    CHECK(progress.json.at("of") == 3);
    CHECK(progress.json.at("progress") == 0.0);
    check_error(ask(c, R"({"class":"CALIBRATE","action":"start","sweeps":1})"), "CALIBRATE", "action", kInProgress);
    check_error(ask(c, R"({"class":"MODE","mode":"calibrate"})"), "MODE", "mode", kInProgress);
    check_error(ask(c, R"({"class":"MODE","mode":"calibrate","speed_deg_s":33})"), "MODE", "mode", kInProgress);
    m = ask(c, R"({"class":"CALIBRATE","action":"query"})");
    CHECK(m.json.at("state") == "running");
    CHECK(m.json.at("of") == 3);  // still the first run
    CHECK(ask(c, R"({"class":"STATUS"})").json.at("mode") == "calibrate");
    m = ask(c, R"({"class":"CALIBRATE","action":"cancel"})", &pushed);
    REQUIRE(m.cls == "CALIBRATE");
    CHECK(m.json.at("state") == "cancelled");
    const Message cancelled = calibrate_event(c, pushed, "cancelled");
    CHECK(cancelled.json.at("reason") == "request");
    check_error(ask(c, R"({"class":"CALIBRATE","action":"cancel"})"), "CALIBRATE", "action", "no calibration is in progress");
    m = ask(c, R"({"class":"MODE","speed_deg_s":33})");
    REQUIRE(m.cls == "MODE");
    CHECK(m.json.at("mode") == "idle");      // back to the mode before the calibration
    CHECK(m.json.at("speed_deg_s") == 33.0);  // the refused MODE above did not set it

    // Capture and calibrate are accepted without devices (they wait for them); leaving
    // calibrate for another mode cancels the run, with an event saying why.
    CHECK(ask(c, R"({"class":"MODE","mode":"capture"})").json.at("mode") == "capture");
    CHECK(ask(c, R"({"class":"MODE","mode":"calibrate"})").json.at("mode") == "calibrate");
    pushed.clear();
    CHECK(ask(c, R"({"class":"MODE","mode":"idle"})", &pushed).json.at("mode") == "idle");
    const Message left = calibrate_event(c, pushed, "cancelled");
    CHECK_THAT(left.json.at("reason").get<std::string>(), Catch::Contains("mode idle"));

    // The configured limits: the line cap, then the client limit.
    check_error(ask(c, R"({"class":"STATUS","id":")" + std::string(kMaxRequestBytes, 'i') + "\"}"), "", "",
                "request longer than " + std::to_string(kMaxRequestBytes) + " bytes");
    std::vector<Connection> others;
    for (int i = 1; i < kMaxClients; ++i) others.push_back(d.connect());
    try {
        (void)d.connect();
        FAIL("a client over max_clients was accepted");
    } catch (const ClientError& e) {
        CHECK_THAT(e.what(), Catch::Contains("too many clients (" + std::to_string(kMaxClients) + " connected)"));
    }
    others.clear();
    // Still up, and the clients gone are gone.
    const auto end = std::chrono::steady_clock::now() + 10s;
    while (ask(c, R"({"class":"STATUS"})").json.at("server").at("clients") != 1 && std::chrono::steady_clock::now() < end)
        std::this_thread::sleep_for(50ms);
    const Message last = ask(c, R"({"class":"STATUS"})");
    CHECK(last.json.at("server").at("clients") == 1);
    CHECK(last.json.at("server").at("clients_refused") == 1);
    CHECK_FALSE(d.process().ended().has_value());
}

TEST_CASE("r2dlidard on the rig refuses PTU targets beyond the unit's limits, a PTU the scheduler owns, a pan too fast",
          "[daemon][protocol]") {
    TempDir dir;
    auto sim = r2d::test::start_rig_sim(R2DSIM_PATH, R2D_SOURCE_DIR, dir);
    const r2d::test::DaemonSettings s = r2d::test::settings_for(*sim, dir);
    Daemon d(dir, "tcp://127.0.0.1:" + std::to_string(s.lidar_port), "tcp://127.0.0.1:" + std::to_string(s.ptu_port),
             "idle", 40.0);
    Connection& c = d.client();
    const json ptu = d.wait_ptu_ready();
    const json& unit = ptu.at("unit");
    const double tilt_res = unit.at("tilt_resolution_arcsec").get<double>();
    const double tilt_max_deg = unit.at("tilt_max").get<double>() * tilt_res / 3600.0;
    for (const char* line : {R"({"class":"STATUS"})", R"({"class":"CONFIG"})", R"({"class":"CALIBRATE","action":"query"})"})
        (void)ask(c, line);  // answered, and without nulls (ask checks)
    INFO(ptu.dump());
    REQUIRE(tilt_max_deg < 89.0);  // rig.toml: TX 9333 positions at 11.571429"/position, +30°

    // Beyond the unit's limits but within the protocol's ranges: refused, naming the axis.
    check_error(ask(c, R"({"class":"PTU","action":"goto","tilt_deg":)" + std::to_string(tilt_max_deg + 0.5) + "}"), "PTU",
                "tilt_deg", "outside the PTU's limits [");
    // rig.toml: PN/PX ±27067 positions at 23.142857"/position, ±174.0°.
    check_error(ask(c, R"({"class":"PTU","action":"goto","pan_deg":179.5,"tilt_deg":0})"), "PTU", "pan_deg",
                "outside the PTU's limits [-174.0");
    // Within them: carried out.
    Message m = ask(c, R"({"class":"PTU","action":"goto","pan_deg":170,"tilt_deg":-3.75,"id":1})");
    INFO(m.json.dump());
    REQUIRE(m.cls == "PTU");
    CHECK(m.json.at("pan_deg") == 170.0);
    CHECK(m.json.at("id") == 1);

    // rig.toml: PU 12000 positions/s at 23.142857"/position, 77.14°/s: a continuous pan faster
    // than that is refused, naming the member; one within it is taken.
    check_error(ask(c, R"({"class":"MODE","mode":"capture","speed_deg_s":95})"), "MODE", "speed_deg_s",
                "above the PTU's maximum pan speed 77.14");
    m = ask(c, R"({"class":"MODE","speed_deg_s":60})");
    REQUIRE(m.cls == "MODE");
    CHECK(m.json.at("mode") == "idle");  // the refused MODE changed nothing
    CHECK(m.json.at("speed_deg_s") == 60.0);

    // In capture the scheduler moves the pan: a goto is refused; a halt stops it (idle again).
    REQUIRE(ask(c, R"({"class":"MODE","mode":"capture"})").cls == "MODE");
    check_error(ask(c, R"({"class":"PTU","action":"goto","pan_deg":10})"), "PTU", "action",
                "the scheduler moves the PTU in mode capture: set MODE idle first");
    m = ask(c, R"({"class":"PTU","action":"halt"})");
    REQUIRE(m.cls == "PTU");
    CHECK(m.json.at("mode") == "idle");
    CHECK(ask(c, R"({"class":"PTU","action":"goto","pan_deg":10})").cls == "PTU");
    CHECK_FALSE(d.process().ended().has_value());
}

namespace {

/// The fuzz's random lines. Every line is non-blank and has no newline inside, so the daemon
/// answers each with exactly one object (an answer or an ERROR).
class LineMaker {
public:
    explicit LineMaker(std::uint64_t seed) : rng_(seed) {}

    std::string line() {
        std::string l;
        switch (pick(9)) {
        case 0: l = random_bytes(1 + pick(300)); break;
        case 1: l = random_json(3).dump(); break;
        case 2: l = request(false).dump(); break;
        case 3: l = request(true).dump(); break;
        case 4: {  // a request cut at a random point
            const std::string full = request(pick(2) == 0).dump();
            l = full.substr(0, 1 + pick(full.size() - 1));
            break;
        }
        case 5: {  // a request with bytes replaced: NUL, invalid UTF-8, control characters
            l = request(false).dump();
            static const char kBad[] = {'\0', '\xff', '\xc3', '\x80', '\x01', '"', '\\', '{', '}'};
            for (std::size_t k = 0, n = 1 + pick(4); k < n; ++k) l[pick(l.size())] = kBad[pick(sizeof kBad)];
            break;
        }
        case 6: l = std::string(kMaxRequestBytes + 1 + pick(3 * kMaxRequestBytes), static_cast<char>('!' + pick(90))); break;
        case 7: {  // a valid request padded to around the cap
            l = request(false).dump();
            const std::size_t target = kMaxRequestBytes - 8 + pick(16);
            if (l.size() < target) l.insert(l.size() - 1, std::string(target - l.size(), ' '));
            break;
        }
        default: l = R"({"class":"STATUS","id":)" + std::to_string(pick(1000)) + "}"; break;
        }
        for (char& ch : l)
            if (ch == '\n') ch = ' ';
        // Blank lines (spaces, tabs, CRs only) get no answer: make every line non-blank. A CR
        // before the newline is stripped, so none may end the line either.
        if (l.find_first_not_of(" \t\r") == std::string::npos) l += '#';
        while (!l.empty() && l.back() == '\r') l.back() = '#';
        return l;
    }

    std::size_t pick(std::size_t n) { return n == 0 ? 0 : static_cast<std::size_t>(rng_() % n); }
    std::mt19937_64& rng() { return rng_; }

private:
    std::string random_bytes(std::size_t n) {
        std::string s;
        for (std::size_t i = 0; i < n; ++i) s.push_back(static_cast<char>(rng_() % 256));
        return s;
    }

    json random_scalar() {
        switch (pick(10)) {
        case 0: return nullptr;
        case 1: return pick(2) == 0;
        case 2: return static_cast<std::int64_t>(rng_()) >> pick(64);
        case 3: return static_cast<std::uint64_t>(rng_());
        case 4: return std::uniform_real_distribution<double>(-400.0, 400.0)(rng_);
        case 5: return std::uniform_real_distribution<double>(-1e300, 1e300)(rng_);
        case 6: return std::string(pick(80), static_cast<char>('a' + pick(26)));
        case 7: return json::array();
        case 8: return json::object();
        default: return static_cast<std::int64_t>(pick(220)) - 110;
        }
    }

    json random_json(int depth) {
        if (depth == 0 || pick(3) == 0) return random_scalar();
        if (pick(2) == 0) {
            json a = json::array();
            for (std::size_t i = 0, n = pick(5); i < n; ++i) a.push_back(random_json(depth - 1));
            return a;
        }
        json o = json::object();
        for (std::size_t i = 0, n = pick(5); i < n; ++i) o[std::string(1 + pick(6), static_cast<char>('a' + pick(26)))] = random_json(depth - 1);
        return o;
    }

    /// A request of a random class with members of that class. `wild`: their values of any
    /// type; otherwise of the right type, mostly in range (so that many are carried out).
    json request(bool wild) {
        static const std::vector<std::pair<std::string, std::vector<std::string>>> kClasses = {
            {"VERSION", {}},
            {"DEVICES", {}},
            {"STATUS", {}},
            {"CONFIG", {}},
            {"WATCH", {"enable", "scans", "sweeps", "status", "events", "fields"}},
            {"MODE", {"mode", "speed_deg_s"}},
            {"CALIBRATE", {"action", "sweeps"}},
            {"PTU", {"action", "pan_deg", "tilt_deg", "speed_deg_s"}},
        };
        const auto& [cls, members] = kClasses[pick(kClasses.size())];
        json r = {{"class", cls}};
        for (const std::string& key : members)
            if (pick(3) != 0) r[key] = wild ? random_json(2) : tame(key);
        if (pick(4) == 0) r["id"] = wild ? random_json(1) : json(pick(100));
        if (wild && pick(4) == 0) r[std::string(1 + pick(8), 'k')] = random_scalar();
        return r;
    }

    /// Of the right type; in the protocol's range four times in five (often within the PTU's
    /// limits too, so that the daemon carries many of them out).
    json tame(const std::string& key) {
        static const std::vector<std::string> kFields = {"x", "y", "z", "intensity", "t", "scan", "beam"};
        const bool in_range = pick(5) != 0;
        const auto uniform = [&](double lo, double hi) { return std::uniform_real_distribution<double>(lo, hi)(rng_); };
        if (key == "mode") return std::vector<std::string>{"idle", "capture", "calibrate"}[pick(3)];
        if (key == "action") return std::vector<std::string>{"start", "cancel", "query", "goto", "halt"}[pick(5)];
        if (key == "sweeps") return in_range ? static_cast<int>(1 + pick(3)) : static_cast<int>(pick(300)) - 150;
        if (key == "speed_deg_s") return in_range ? uniform(1.0, 90.0) : uniform(-5.0, 200.0);
        if (key == "pan_deg") return in_range ? uniform(-175.0, 175.0) : uniform(-400.0, 400.0);
        if (key == "tilt_deg") return in_range ? uniform(-40.0, 35.0) : uniform(-200.0, 200.0);
        if (key == "fields") {
            json f = json::array();
            for (std::size_t i = 0, n = pick(4); i < n; ++i) f.push_back(kFields[pick(kFields.size())]);
            return f;
        }
        return pick(2) == 0;  // enable, scans, sweeps, status, events
    }

    std::mt19937_64 rng_;
};

std::uint64_t fuzz_seed() {
    if (const char* env = std::getenv("R2D_FUZZ_SEED"); env && *env) return std::strtoull(env, nullptr, 0);
    return std::random_device{}();
}

}  // namespace

TEST_CASE("random, truncated and hostile lines never crash r2dlidard nor leak a connection", "[daemon][protocol][fuzz]") {
    const std::uint64_t seed = fuzz_seed();
    INFO("fuzz seed " << seed << " (rerun with R2D_FUZZ_SEED=" << seed << ")");
    TempDir dir;
    auto sim = r2d::test::start_rig_sim(R2DSIM_PATH, R2D_SOURCE_DIR, dir);
    const r2d::test::DaemonSettings s = r2d::test::settings_for(*sim, dir);
    Daemon d(dir, "tcp://127.0.0.1:" + std::to_string(s.lidar_port), "tcp://127.0.0.1:" + std::to_string(s.ptu_port),
             "capture", 40.0);
    (void)d.wait_ptu_ready();
    const pid_t pid = d.process().pid();
    // The baseline: the daemon with its devices and this one client, settled (two equal reads).
    std::size_t baseline = open_fds(pid);
    for (std::size_t again = 0; again != baseline;) {
        std::this_thread::sleep_for(200ms);
        again = baseline;
        baseline = open_fds(pid);
    }
    REQUIRE(baseline > 0);

    constexpr int kThreads = 8;
    constexpr int kConnectionsPerThread = 150;
    std::mutex failures_mutex;
    std::vector<std::string> failures;
    std::atomic<int> checked{0};
    std::atomic<int> lines_sent{0};
    std::atomic<int> failure_count{0};
    const auto fail = [&](const std::string& what) {
        ++failure_count;
        std::lock_guard lock(failures_mutex);
        if (failures.size() < 10) failures.push_back(what);  // the first few say enough
    };
    // Two clients that watch everything and never read: their queues fill and drop meanwhile.
    std::vector<Connection> stalled;
    for (int i = 0; i < 2; ++i) {
        stalled.push_back(d.connect());
        stalled.back().send_raw(R"({"class":"WATCH","scans":true,"sweeps":true,"status":true,"events":true})" "\n");
    }
    std::vector<std::thread> threads;
    for (int t = 0; t < kThreads; ++t) {
        threads.emplace_back([&, t] {
            LineMaker maker(seed * 1000 + static_cast<std::uint64_t>(t));
            for (int round = 0; round < kConnectionsPerThread; ++round) {
                const std::string where = "thread " + std::to_string(t) + " connection " + std::to_string(round);
                try {
                    Connection c = d.connect();
                    std::string batch;
                    std::size_t lines = 1 + maker.pick(12);
                    for (std::size_t i = 0; i < lines; ++i) batch += maker.line() + "\n";
                    if (maker.pick(25) == 0) {  // a 1 MiB line without JSON in sight
                        batch = std::string(std::size_t{1} << 20, static_cast<char>('!' + maker.pick(90))) + "\n" + batch;
                        ++lines;
                    }
                    lines_sent += static_cast<int>(lines);
                    switch (maker.pick(5)) {
                    case 0: {  // half a line more, then gone without reading
                        const std::string extra = maker.line();
                        c.send_raw(batch + extra.substr(0, 1 + maker.pick(extra.size())));
                        break;
                    }
                    case 1: {  // watching clouds, reads a few bytes of whatever comes, then gone
                        c.send_raw(R"({"class":"WATCH","scans":true,"sweeps":true})" "\n" + batch);
                        char buf[700];
                        (void)::recv(c.fd(), buf, 1 + maker.pick(sizeof buf), 0);
                        break;
                    }
                    default: {  // every line answered, in a well-formed stream, then a half-close
                        // Sent in random pieces, as a slow or bursty client would.
                        for (std::size_t at = 0; at < batch.size();) {
                            const std::size_t n = 1 + maker.pick(std::min<std::size_t>(batch.size() - at, 2000));
                            c.send_raw(std::string_view(batch).substr(at, n));
                            at += n;
                        }
                        c.shutdown_send();
                        std::size_t answers = 0;
                        try {
                            for (;;) {
                                const Message m = c.read(kReadLimit);
                                if (const std::string null_at = first_null(m.json); !null_at.empty())
                                    fail(where + ": a null at " + null_at + " in " + m.cls);
                                if (is_answer(m)) ++answers;
                            }
                        } catch (const ClientError& e) {
                            if (e.kind() != ClientError::Kind::closed) throw;
                        }
                        if (answers != lines)
                            fail(where + ": " + std::to_string(answers) + " answers to " + std::to_string(lines) +
                                 " lines: " + json(batch).dump(-1, ' ', false, json::error_handler_t::replace).substr(0, 2000));
                        ++checked;
                        break;
                    }
                    }
                } catch (const std::exception& e) {
                    fail(where + ": " + e.what());
                }
            }
        });
    }
    for (auto& th : threads) th.join();
    stalled.clear();
    for (const std::string& f : failures) FAIL_CHECK(f);
    CHECK(failure_count == 0);
    CHECK(checked > 0);
    INFO(lines_sent << " lines on " << kThreads * kConnectionsPerThread << " connections, " << checked << " answered in full");

    // The process lives and answers; every connection but this one is released, fds included.
    REQUIRE_FALSE(d.process().ended().has_value());
    Connection& c = d.client();
    const auto end = std::chrono::steady_clock::now() + 15s;
    std::size_t fds = open_fds(pid);
    json server;
    for (;;) {
        const Message status = c.request(r2d::client::StatusRequest{}, kReadLimit);
        REQUIRE(status.cls == "STATUS");
        server = status.json.at("server");
        fds = open_fds(pid);
        if ((server.at("clients") == 1 && fds == baseline) || std::chrono::steady_clock::now() > end) break;
        std::this_thread::sleep_for(100ms);
    }
    INFO("STATUS server " << server.dump() << "; " << fds << " fds open, " << baseline << " before");
    CHECK(server.at("clients") == 1);
    CHECK(server.at("clients_accepted") == 1 + 2 + kThreads * kConnectionsPerThread);
    CHECK(server.at("clients_refused") == 0);
    CHECK(fds == baseline);
    (void)ask(c, R"({"class":"STATUS"})");  // no null in it (ask checks)
    // And it still does its job: the PTU answers through it, a fresh client is served.
    CHECK(d.device("ptu").value("state", "") == "ready");
    Connection fresh = d.connect();
    CHECK(fresh.request(r2d::client::VersionRequest{}).cls == "VERSION");
}
