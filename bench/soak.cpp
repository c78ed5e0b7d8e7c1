// soak: the real r2dlidard on the real r2dsim rig (config/sim/rig.toml, LIDAR and PTU on TCP) for
// hours, in capture mode, with clients, and faults injected one at a time on a seeded random
// schedule: the LIDAR's unplug, stall, checksum corruption, byte drops, garbage, hardware-fault
// blocks and a frozen timer; the PTU's lost replies, garbage, stall, unplug and limit events; a
// slow client whose bounded queue drops frames; clients that connect, subscribe and leave over
// and over; SIGHUP (configuration reload); the daemon stopped for a moment (SIGSTOP, as on a
// loaded host). After each fault it waits for the daemon to be whole again (LIDAR streaming, PTU
// ready, scan frames arriving, for --settle-s in a row) and records the time.
// At the end it accounts for every scan (r2dsim's `stats` against the daemon's counters against
// what the clients received), every incomplete sweep (each must overlap a fault), the slow
// client's losses (what it missed against what the daemon says it dropped), and samples the
// daemon's and the simulator's RSS, open fds and CPU from /proc. It writes a markdown report (a
// table per time bucket, per fault kind, the loss ledger, a growth verdict) and a CSV time series.
// Exit 0 when every fault recovered and every loss is explained (and, for runs of an hour or
// more, nothing grows), 1 otherwise, 2 on a usage error, 3 when the rig cannot be started.
#include "daemon_rig.hpp"
#include "r2d/client/connection.hpp"
#include "r2d/client/requests.hpp"
#include "r2d/sim/control_client.hpp"

#include "r2d/common/cli.hpp"
#include <nlohmann/json.hpp>

#include <poll.h>
#include <sys/socket.h>
#include <sys/un.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <csignal>
#include <cstring>
#include <filesystem>
#include <functional>
#include <iostream>
#include <limits>
#include <map>
#include <mutex>
#include <numeric>
#include <random>
#include <set>

namespace {

using namespace std::chrono_literals;
using namespace r2d::bench;
using nlohmann::json;
namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

std::atomic<bool> g_interrupted{false};
extern "C" void on_interrupt(int) { g_interrupted = true; }

constexpr std::int64_t kSecondNs = 1'000'000'000;

/// "4h", "90m", "1h30m", "120s", "300" (seconds); std::nullopt when malformed or not positive.
std::optional<double> parse_duration_s(const std::string& text) {
    if (text.empty()) return std::nullopt;
    double total = 0.0;
    std::size_t i = 0;
    while (i < text.size()) {
        std::size_t used = 0;
        double v = 0.0;
        try {
            v = std::stod(text.substr(i), &used);
        } catch (const std::exception&) {
            return std::nullopt;
        }
        i += used;
        double unit = 1.0;
        if (i < text.size()) {
            const char u = text[i++];
            if (u == 'h') unit = 3600.0;
            else if (u == 'm') unit = 60.0;
            else if (u == 's') unit = 1.0;
            else return std::nullopt;
        }
        total += v * unit;
    }
    if (!(total > 0.0)) return std::nullopt;
    return total;
}

double seconds_between(std::int64_t from_ns, std::int64_t to_ns) { return static_cast<double>(to_ns - from_ns) * 1e-9; }

double median(std::vector<double> v) {
    if (v.empty()) return std::nan("");
    std::sort(v.begin(), v.end());
    const std::size_t n = v.size();
    return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

/// Least-squares slope of y over x (units of y per unit of x); NaN with fewer than 2 points.
double slope(const std::vector<double>& x, const std::vector<double>& y) {
    const std::size_t n = x.size();
    if (n < 2) return std::nan("");
    const double mx = std::accumulate(x.begin(), x.end(), 0.0) / static_cast<double>(n);
    const double my = std::accumulate(y.begin(), y.end(), 0.0) / static_cast<double>(n);
    double sxy = 0.0, sxx = 0.0;
    for (std::size_t i = 0; i < n; ++i) {
        sxy += (x[i] - mx) * (y[i] - my);
        sxx += (x[i] - mx) * (x[i] - mx);
    }
    return sxx > 0.0 ? sxy / sxx : std::nan("");
}

std::uint64_t u64(const json& j, std::initializer_list<const char*> path) {
    const json* at = &j;
    for (const char* key : path) {
        if (!at->is_object() || !at->contains(key)) return 0;
        at = &at->at(key);
    }
    return at->is_number() ? at->get<std::uint64_t>() : 0;
}

// ---- the daemon's NOTIFY_SOCKET, read as systemd would -------------------------------------

/// A unix datagram socket the daemon sends sd_notify messages to; a thread keeps reading it (a
/// sender blocks when the queue is full) and notes READY/RELOADING counts and the longest gap
/// between watchdog pings.
class NotifyListener {
public:
    explicit NotifyListener(const std::string& path) : path_(path) {
        fd_ = ::socket(AF_UNIX, SOCK_DGRAM | SOCK_CLOEXEC, 0);
        sockaddr_un addr{};
        addr.sun_family = AF_UNIX;
        if (fd_ < 0 || path.size() >= sizeof addr.sun_path) throw std::runtime_error("cannot make the notify socket " + path);
        std::memcpy(addr.sun_path, path.c_str(), path.size() + 1);
        ::unlink(path.c_str());
        if (::bind(fd_, reinterpret_cast<const sockaddr*>(&addr), sizeof addr) != 0)
            throw std::runtime_error("cannot bind the notify socket " + path + ": " + std::strerror(errno));
        thread_ = std::thread([this] { run(); });
    }
    ~NotifyListener() {
        stop_ = true;
        thread_.join();
        ::close(fd_);
        ::unlink(path_.c_str());
    }
    NotifyListener(const NotifyListener&) = delete;
    NotifyListener& operator=(const NotifyListener&) = delete;

    [[nodiscard]] const std::string& path() const { return path_; }
    std::size_t count(const std::string& needle) {
        std::lock_guard lock(mutex_);
        return counts_[needle];
    }
    /// The longest time between two WATCHDOG=1 pings since `from_ns` (from that instant when
    /// none came since), and the current gap.
    double max_watchdog_gap_s() {
        std::lock_guard lock(mutex_);
        return std::max(max_gap_s_, last_ping_ns_ ? seconds_between(last_ping_ns_, monotonic_ns()) : 0.0);
    }
    std::size_t pings() {
        std::lock_guard lock(mutex_);
        return pings_;
    }

private:
    void run() {
        char buf[4096];
        while (!stop_) {
            pollfd p{fd_, POLLIN, 0};
            if (::poll(&p, 1, 100) <= 0) continue;
            const ssize_t n = ::recv(fd_, buf, sizeof buf, 0);
            if (n <= 0) continue;
            const std::string m(buf, static_cast<std::size_t>(n));
            const std::int64_t now = monotonic_ns();
            std::lock_guard lock(mutex_);
            for (const char* key : {"READY=1", "RELOADING=1", "STOPPING=1"})
                if (m.find(key) != std::string::npos) ++counts_[key];
            if (m.find("WATCHDOG=1") != std::string::npos) {
                if (last_ping_ns_) max_gap_s_ = std::max(max_gap_s_, seconds_between(last_ping_ns_, now));
                last_ping_ns_ = now;
                ++pings_;
            }
        }
    }

    std::string path_;
    int fd_ = -1;
    std::atomic<bool> stop_{false};
    std::mutex mutex_;
    std::map<std::string, std::size_t> counts_;
    std::int64_t last_ping_ns_ = 0;
    double max_gap_s_ = 0.0;
    std::size_t pings_ = 0;
    std::thread thread_;
};

// ---- what the clients saw -------------------------------------------------------------------

struct SweepEvent {
    std::int64_t ns = 0;  ///< when the SWEEP event arrived
    std::uint64_t id = 0;
    bool complete = false;
    std::string reason;
};

struct HalfSweep {
    std::int64_t ns = 0;
    bool complete = false;
    std::string reason;
};

/// Everything the long-lived clients read, shared between their threads and the scheduler.
struct Record {
    std::mutex mutex;
    std::vector<std::uint64_t> scan_seqs;       ///< first_scan of every scan frame, in order
    std::vector<std::int64_t> scan_arrival_ns;  ///< when each arrived
    std::vector<std::int64_t> latency_ns;       ///< arrival - received_ns, per scan frame
    std::uint64_t main_dropped = 0;             ///< the last scan frame's `dropped`
    std::vector<SweepEvent> sweeps;
    std::vector<HalfSweep> halves;
    std::uint64_t sweep_client_dropped = 0;
    std::vector<std::pair<std::int64_t, json>> device_events;
    std::vector<std::int64_t> tilt_changes_ns;  ///< BIAS decisions that changed α (the tilt follows it)
    std::size_t main_reconnects = 0;
    std::size_t sweep_reconnects = 0;
    std::atomic<std::int64_t> last_scan_ns{0};
};

/// A client thread that reads one connection until stopped, handing every message to `on`;
/// it reconnects (and counts it) when the daemon closes the connection.
class ClientThread {
public:
    ClientThread(std::string socket, r2d::client::WatchRequest watch, std::function<void(const r2d::client::Message&)> on,
                 std::size_t& reconnects, std::mutex& mutex)
        : thread_([this, socket = std::move(socket), watch, on = std::move(on), &reconnects, &mutex] {
              bool first = true;
              while (!stop_) {
                  std::optional<r2d::client::Connection> c = connect_when_listening(socket, 5s);
                  if (!c) continue;
                  if (!first) {
                      std::lock_guard lock(mutex);
                      ++reconnects;
                  }
                  first = false;
                  try {
                      if (c->request(watch).cls != "WATCH") throw std::runtime_error("WATCH refused");
                      watching_ = true;
                      while (!stop_)
                          if (auto m = c->read_for(200ms)) on(*m);
                  } catch (const std::exception& e) {
                      std::fprintf(stderr, "soak: a client's connection failed: %s\n", e.what());
                  }
              }
          }) {}
    ~ClientThread() {
        stop_ = true;
        thread_.join();
    }
    ClientThread(const ClientThread&) = delete;
    ClientThread& operator=(const ClientThread&) = delete;
    /// True once its first WATCH was answered (within `timeout`).
    bool wait_watching(std::chrono::milliseconds timeout) const {
        const auto end = Clock::now() + timeout;
        while (!watching_ && Clock::now() < end) std::this_thread::sleep_for(10ms);
        return watching_;
    }

private:
    std::atomic<bool> stop_{false};
    std::atomic<bool> watching_{false};
    std::thread thread_;
};

void on_main_message(Record& rec, const r2d::client::Message& m) {
    const std::int64_t now = monotonic_ns();
    std::lock_guard lock(rec.mutex);
    if (m.cls == "CLOUD" && m.cloud && m.cloud->header.kind == r2d::client::CloudKind::scan) {
        const auto& h = m.cloud->header;
        rec.scan_seqs.push_back(h.first_scan);
        rec.scan_arrival_ns.push_back(now);
        rec.latency_ns.push_back(h.received_ns ? now - *h.received_ns : -1);
        rec.main_dropped = h.dropped;
        rec.last_scan_ns = now;
    } else if (m.cls == "SWEEP") {
        rec.sweeps.push_back({now, m.json.value("sweep", std::uint64_t{0}), m.json.value("complete", false),
                              m.json.value("reason", std::string())});
    } else if (m.cls == "DEVICE") {
        rec.device_events.emplace_back(now, m.json);
    } else if (m.cls == "BIAS" && m.json.value("changed", false)) {
        rec.tilt_changes_ns.push_back(now);
    }
}

void on_sweep_message(Record& rec, const r2d::client::Message& m) {
    if (m.cls != "CLOUD" || !m.cloud) return;
    std::lock_guard lock(rec.mutex);
    rec.halves.push_back({monotonic_ns(), m.cloud->header.complete, m.cloud->header.incomplete_reason});
    rec.sweep_client_dropped = m.cloud->header.dropped;
}

// ---- faults ---------------------------------------------------------------------------------

enum class Kind {
    unplug, stall, corrupt, drop, garbage, hwfault, freeze,
    ptu_lost_reply, ptu_garbage, ptu_stall, ptu_unplug, ptu_limit_event,
    slow_client, reconnect_clients, sighup, daemon_pause,
};
constexpr Kind kAllKinds[] = {Kind::unplug,       Kind::stall,         Kind::corrupt,      Kind::drop,
                              Kind::garbage,      Kind::hwfault,       Kind::freeze,       Kind::ptu_lost_reply,
                              Kind::ptu_garbage,  Kind::ptu_stall,     Kind::ptu_unplug,   Kind::ptu_limit_event,
                              Kind::slow_client,  Kind::reconnect_clients, Kind::sighup, Kind::daemon_pause};

const char* name_of(Kind k) {
    switch (k) {
        case Kind::unplug: return "lidar unplug";
        case Kind::stall: return "lidar stall";
        case Kind::corrupt: return "lidar corrupt";
        case Kind::drop: return "lidar drop";
        case Kind::garbage: return "lidar garbage";
        case Kind::hwfault: return "lidar hwfault";
        case Kind::freeze: return "lidar freeze";
        case Kind::ptu_lost_reply: return "ptu lost_reply";
        case Kind::ptu_garbage: return "ptu garbage";
        case Kind::ptu_stall: return "ptu stall";
        case Kind::ptu_unplug: return "ptu unplug";
        case Kind::ptu_limit_event: return "ptu limit_event";
        case Kind::slow_client: return "slow client";
        case Kind::reconnect_clients: return "reconnecting clients";
        case Kind::sighup: return "SIGHUP";
        case Kind::daemon_pause: return "daemon paused";
    }
    return "?";
}

/// One fault as drawn from the schedule, and what became of it.
struct Fault {
    Kind kind = Kind::unplug;
    std::string request;       ///< r2dsim control request (or a description for client faults)
    std::string clear;         ///< the request that ends a rate fault after `duration_ms`
    int duration_ms = 0;       ///< how long the fault lasts (0: instantaneous)
    int param = 0;             ///< slow client: ms between reads; reconnecting clients: cycles
    std::int64_t start_ns = 0;
    std::int64_t end_ns = 0;   ///< the fault's own end (the simulator's window, the client's run)
    bool recovered = false;
    double recovery_s = 0.0;   ///< end_ns -> the first instant of the healthy stretch
    bool left_state = false;   ///< a device left streaming/ready in the window
    std::string note;          ///< what the check after it found
    bool unexplained = false;  ///< a loss the fault does not explain (slow client, reconnects)
    bool injected = true;      ///< false when r2dsim refused the request
    std::int64_t healthy_ns = 0;  ///< the start of the healthy stretch (0: never)
    std::uint64_t seed = 0;    ///< for the client faults' own choices
    json pre_sim, pre_status, post_sim, post_status;  ///< counters just before and after recovery
};

/// Draws the parameters of a fault of `kind` in ranges that a real unit or a real client may
/// show, durations at most `max_ms` (0: no cap). Only the seeded generator decides, so a seed
/// gives the same schedule.
Fault draw_fault(std::mt19937_64& rng, Kind kind, int max_ms) {
    auto uniform = [&](int lo, int hi) {
        if (max_ms > 0 && lo >= 100) {  // a duration: capped, its range kept in proportion
            hi = std::min(hi, max_ms);
            lo = std::min(lo, hi / 2);
        }
        return std::uniform_int_distribution<int>(lo, hi)(rng);
    };
    auto count = [&](int lo, int hi) { return std::uniform_int_distribution<int>(lo, hi)(rng); };
    auto real = [&](double lo, double hi) { return std::uniform_real_distribution<double>(lo, hi)(rng); };
    Fault f;
    f.seed = rng();
    f.kind = kind;
    char buf[96];
    switch (f.kind) {
        case Kind::unplug: f.duration_ms = uniform(500, 4000); f.request = "unplug " + std::to_string(f.duration_ms); break;
        case Kind::stall: f.duration_ms = uniform(200, 3000); f.request = "stall " + std::to_string(f.duration_ms); break;
        case Kind::freeze: f.duration_ms = uniform(200, 3000); f.request = "freeze " + std::to_string(f.duration_ms); break;
        case Kind::hwfault:
            f.duration_ms = uniform(100, 2000);
            f.request = "hwfault " + std::to_string(count(21, 97)) + " " + std::to_string(f.duration_ms);
            break;
        case Kind::corrupt:
            f.duration_ms = uniform(1000, 8000);
            std::snprintf(buf, sizeof buf, "corrupt %.3f", real(0.01, 0.4));
            f.request = buf;
            f.clear = "corrupt 0";
            break;
        case Kind::drop:
            f.duration_ms = uniform(500, 5000);
            std::snprintf(buf, sizeof buf, "drop %.5f", real(0.00002, 0.002));
            f.request = buf;
            f.clear = "drop 0";
            break;
        case Kind::garbage: f.request = "garbage " + std::to_string(count(1, 4000)); break;
        case Kind::ptu_lost_reply:
            f.duration_ms = uniform(1000, 8000);
            std::snprintf(buf, sizeof buf, "ptu lost_reply %.3f", real(0.02, 0.5));
            f.request = buf;
            f.clear = "ptu lost_reply 0";
            break;
        case Kind::ptu_garbage: f.request = "ptu garbage " + std::to_string(count(1, 300)); break;
        case Kind::ptu_stall: f.duration_ms = uniform(200, 3000); f.request = "ptu stall " + std::to_string(f.duration_ms); break;
        case Kind::ptu_unplug: f.duration_ms = uniform(500, 4000); f.request = "ptu unplug " + std::to_string(f.duration_ms); break;
        case Kind::ptu_limit_event: f.request = std::string("ptu limit_event ") + (count(0, 1) ? "P" : "T"); break;
        case Kind::slow_client:
            f.duration_ms = uniform(3000, 20000);
            f.param = count(50, 500);
            f.request = "a client watching scans reads one message every " + std::to_string(f.param) + " ms for " +
                        std::to_string(f.duration_ms) + " ms";
            break;
        case Kind::reconnect_clients:
            f.param = count(5, 60);
            f.request = std::to_string(f.param) + " connect, WATCH, read a little, disconnect cycles";
            break;
        case Kind::sighup: f.request = "SIGHUP, the configuration unchanged"; break;
        case Kind::daemon_pause:
            f.duration_ms = uniform(100, 1500);
            f.request = "SIGSTOP, SIGCONT after " + std::to_string(f.duration_ms) + " ms (a loaded or swapping host)";
            break;
    }
    return f;
}

/// The ready line's `priority` field in words: r2dsim runs at `--realtime 10` since it stands for
/// two devices with processors of their own, so that a loaded test machine does not starve it
/// into faults nobody injected (its late wake-ups are reported either way).
std::string priority_words(const std::string& ready_line) {
    const std::string value = field_of(ready_line, "priority");
    if (value.empty()) return "an unreported priority";
    if (value.rfind("fifo:", 0) == 0) return "SCHED_FIFO " + value.substr(5);
    if (value.rfind("nice:", 0) == 0) return "nice " + value.substr(5) + " (SCHED_FIFO refused)";
    return "normal priority (SCHED_FIFO and nice -10 refused)";
}

/// A time the host did not run r2dsim: its timer woke `late_ns` after it was due.
/// Only a stall of kHostStallCuts or more can cut a sweep (the shortest timeout on the way is the
/// LIDAR driver's 250 ms of silence); shorter ones are listed and excuse nothing.
constexpr std::int64_t kHostStallCuts = 200'000'000;
struct HostStall {
    std::int64_t end_ns = 0;   ///< CLOCK_MONOTONIC of the late wake-up
    std::int64_t late_ns = 0;
};

/// One /proc sample of both processes.
struct Sample {
    std::int64_t ns = 0;
    double daemon_rss_mib = 0, sim_rss_mib = 0;
    double daemon_peak_mib = -1, sim_peak_mib = -1;  ///< peak RSS since the previous sample; -1: unknown
    int daemon_fds = 0, sim_fds = 0;
    double daemon_cpu_s = 0, sim_cpu_s = 0;  ///< cumulative utime+stime
    std::size_t scans_received = 0;
    std::size_t faults = 0;
};

struct Options {
    double duration_s = 600.0;
    std::uint64_t seed = 1;
    double fault_interval_s = 60.0;
    double min_gap_s = 3.0;
    double recovery_bound_s = 30.0;
    double settle_s = 3.0;
    int max_fault_ms = 0;
    double bucket_s = 3600.0;
    double interim_s = 1800.0;  ///< an interim report this often (0: none)
    double sample_s = 10.0;
    double speed_deg_s = 20.0;
    double warmup_s = 20.0;
    std::string report = "soak.md";
    std::string series;
    std::string keep_dir;
};

/// The processes, the clients and the schedule's state.
class Soak {
public:
    Soak(const Options& o, const fs::path& dir) : o_(o), dir_(dir), rng_(o.seed) {}

    int run();

private:
    void start_rig();
    std::string sim_control(const std::string& request);
    json sim_stats();
    json daemon_status();
    bool healthy(const json& status, std::int64_t since_ns, std::string* why = nullptr);
    void sample_if_due();
    void wait_until(std::int64_t until_ns);
    void inject(Fault& f);
    void run_slow_client(Fault& f);
    void run_reconnecting_clients(Fault& f);
    void await_recovery(Fault& f);
    void snapshot_at_end();
    void write_interim_if_due();
    void collect_host_stalls();
    void write_host(std::ostream& md) const;
    int write_report();
    std::size_t write_sweeps(std::ostream& md);
    bool write_growth(std::ostream& md, double wall_s);

    Options o_;
    fs::path dir_;
    std::mt19937_64 rng_;
    std::vector<Kind> deck_;  // every kind once per round, in a shuffled order
    std::unique_ptr<Child> sim_;
    std::unique_ptr<NotifyListener> notify_;
    std::unique_ptr<Child> daemon_;
    std::string ready_;
    std::string control_path_;
    std::string socket_;
    std::string config_path_;
    std::string config_text_;
    std::optional<r2d::client::Connection> status_conn_;
    Record rec_;
    std::unique_ptr<ClientThread> main_client_;
    std::unique_ptr<ClientThread> sweep_client_;
    std::vector<Fault> faults_;
    std::vector<Sample> samples_;
    std::int64_t t0_ns_ = 0;
    std::int64_t next_sample_ns_ = 0;
    std::size_t status_failures_ = 0;
    json end_sim_stats_, end_status_;
    std::string fatal_;
    std::string sim_priority_;
    std::int64_t end_snapshot_ns_ = std::numeric_limits<std::int64_t>::max();
    bool interim_ = false;  // write_report() is writing an interim report
    std::int64_t next_interim_ns_ = 0;
    std::vector<HostStall> host_stalls_;
    std::size_t persistent_clients_ = 3;  // the main, sweep and status connections
};

void Soak::start_rig() {
    control_path_ = (dir_ / "sim.ctl").string();
    sim_ = std::make_unique<Child>(
        std::vector<std::string>{R2DSIM_PATH, "--config", R2D_SOURCE_DIR "/config/sim/rig.toml", "--tcp", "127.0.0.1:0",
                                 "--ptu-tcp", "127.0.0.1:0", "--control", control_path_, "--log-level", "warn",
                                 "--realtime", "10"},
        true, (dir_ / "r2dsim.log").string());
    ready_ = sim_->read_line();
    if (ready_.rfind("ready", 0) != 0) throw std::runtime_error("r2dsim printed no ready line (got '" + ready_ + "')");
    sim_->drain_stdout();
    sim_priority_ = priority_words(ready_);

    socket_ = (dir_ / "r2dlidard.sock").string();
    DaemonSettings s;
    s.sim_ready_line = ready_;
    s.socket = socket_;
    s.state_directory = (dir_ / "state").string();
    s.speed_deg_s = o_.speed_deg_s;
    config_text_ = daemon_config_text(s);
    config_path_ = (dir_ / "r2dlidard.toml").string();
    std::ofstream(config_path_) << config_text_;

    notify_ = std::make_unique<NotifyListener>((dir_ / "notify.sock").string());
    ::setenv("NOTIFY_SOCKET", notify_->path().c_str(), 1);
    ::setenv("WATCHDOG_USEC", "4000000", 1);  // pings every 2 s; the soak notes the longest gap
    ::unsetenv("WATCHDOG_PID");
    daemon_ = std::make_unique<Child>(std::vector<std::string>{R2DLIDARD_PATH, "--config", config_path_}, false,
                                      (dir_ / "r2dlidard.log").string());
    ::unsetenv("NOTIFY_SOCKET");
    ::unsetenv("WATCHDOG_USEC");
    status_conn_ = connect_when_listening(socket_, 20s);
    if (!status_conn_) throw std::runtime_error("cannot connect to r2dlidard at " + socket_);

    r2d::client::WatchRequest scans;
    scans.scans = true;
    scans.events = true;
    main_client_ = std::make_unique<ClientThread>(socket_, scans, [this](const r2d::client::Message& m) { on_main_message(rec_, m); },
                                                  rec_.main_reconnects, rec_.mutex);
    r2d::client::WatchRequest sweeps;
    sweeps.sweeps = true;
    sweeps.fields = r2d::client::FieldSet();
    for (const r2d::client::Field f : {r2d::client::Field::x, r2d::client::Field::y, r2d::client::Field::z}) sweeps.fields.insert(f);
    sweep_client_ = std::make_unique<ClientThread>(socket_, sweeps, [this](const r2d::client::Message& m) { on_sweep_message(rec_, m); },
                                                   rec_.sweep_reconnects, rec_.mutex);
    // The ledger counts every scan published from the start: the main client must be watching
    // before the LIDAR streams (its handshake takes far longer than this).
    if (!main_client_->wait_watching(10s) || !sweep_client_->wait_watching(10s))
        throw std::runtime_error("the soak's clients could not WATCH");
    const json st = daemon_status();
    if (u64(st, {"capture", "scans_published"}) != 0)
        std::fprintf(stderr, "soak: %llu scans were published before the main client watched; the ledger will show them\n",
                     static_cast<unsigned long long>(u64(st, {"capture", "scans_published"})));
}

std::string Soak::sim_control(const std::string& request) {
    std::ostringstream out, err;
    const r2d::sim::ControlExit rc = r2d::sim::send_control_request(control_path_, request, out, err, 5000);
    std::string reply = out.str();
    if (!reply.empty() && reply.back() == '\n') reply.pop_back();
    if (rc != r2d::sim::ControlExit::ok) return "error: " + (reply.empty() ? err.str() : reply);
    return reply;
}

json Soak::sim_stats() {
    const std::string r = sim_control("stats");
    const std::string p = sim_control("ptu stats");
    if (r.rfind("ok ", 0) != 0 || p.rfind("ok ", 0) != 0) return json();
    json j = json::parse(r.substr(3), nullptr, false);
    j["ptu"] = json::parse(p.substr(3), nullptr, false);
    return j;
}

json Soak::daemon_status() {
    try {
        if (!status_conn_) status_conn_ = connect_when_listening(socket_, 2s);
        if (!status_conn_) return json();
        const r2d::client::Message m = status_conn_->request(r2d::client::StatusRequest{}, 5s);
        if (m.cls == "STATUS") return m.json;
    } catch (const r2d::client::ClientError& e) {
        std::fprintf(stderr, "soak: STATUS failed: %s\n", e.what());
        status_conn_.reset();
    }
    ++status_failures_;
    return json();
}

const json* device_of(const json& status, const std::string& name) {
    if (!status.is_object() || !status.contains("devices")) return nullptr;
    for (const json& d : status.at("devices"))
        if (d.value("device", "") == name) return &d;
    return nullptr;
}

std::string state_of(const json& status, const std::string& name) {
    const json* d = device_of(status, name);
    return d ? d->value("state", std::string("?")) : std::string("?");
}

/// Whole again: in capture, the LIDAR streaming, the PTU ready, and a scan frame arrived after
/// `since_ns` (published scans need both devices).
bool Soak::healthy(const json& status, std::int64_t since_ns, std::string* why) {
    const std::string lidar = state_of(status, "lidar"), ptu = state_of(status, "ptu");
    const std::string mode = status.is_object() ? status.value("mode", std::string("?")) : std::string("no STATUS");
    const bool scans = rec_.last_scan_ns.load() > since_ns;
    if (why) *why = "mode " + mode + ", lidar " + lidar + ", ptu " + ptu + (scans ? "" : ", no scan frame since");
    return mode == "capture" && lidar == "streaming" && ptu == "ready" && scans;
}

void Soak::sample_if_due() {
    const std::int64_t now = monotonic_ns();
    if (now < next_sample_ns_) return;
    next_sample_ns_ = now + static_cast<std::int64_t>(o_.sample_s * 1e9);
    if (!daemon_->running() || !sim_->running()) {
        if (fatal_.empty()) fatal_ = daemon_->pid <= 0 ? "r2dlidard ended (wait status " + std::to_string(daemon_->ended_status) + ")"
                                                       : "r2dsim ended";
        return;
    }
    Sample s;
    s.ns = now;
    s.daemon_rss_mib = status_mib(daemon_->pid, "VmRSS");
    s.sim_rss_mib = status_mib(sim_->pid, "VmRSS");
    s.daemon_peak_mib = peak_rss_mib_since_last(daemon_->pid);
    s.sim_peak_mib = peak_rss_mib_since_last(sim_->pid);
    s.daemon_fds = fd_count(daemon_->pid);
    s.sim_fds = fd_count(sim_->pid);
    s.daemon_cpu_s = cpu_seconds(daemon_->pid);
    s.sim_cpu_s = cpu_seconds(sim_->pid);
    {
        std::lock_guard lock(rec_.mutex);
        s.scans_received = rec_.scan_seqs.size();
    }
    s.faults = faults_.size();
    samples_.push_back(s);
    collect_host_stalls();
}

/// r2dsim's recent late wake-ups not seen yet (it keeps the latest 64; a sample every 10 s
/// sees them all unless the host stalled it over 60 times in between).
void Soak::collect_host_stalls() {
    const std::string r = sim_control("stats");
    if (r.rfind("ok ", 0) != 0) return;
    const json j = json::parse(r.substr(3), nullptr, false);
    if (!j.is_object() || !j.contains("late_recent") || !j["late_recent"].is_array()) return;
    const std::int64_t seen = host_stalls_.empty() ? 0 : host_stalls_.back().end_ns;
    for (const json& e : j["late_recent"]) {
        if (!e.is_array() || e.size() != 2 || !e[0].is_number_integer() || !e[1].is_number()) continue;
        const std::int64_t at = e[0].get<std::int64_t>();
        if (at > seen) host_stalls_.push_back({at, static_cast<std::int64_t>(e[1].get<double>() * 1e6)});
    }
}

/// Sleeps until `until_ns`, sampling /proc on the way; returns early when interrupted or when a
/// process ended.
void Soak::wait_until(std::int64_t until_ns) {
    while (!g_interrupted && fatal_.empty()) {
        sample_if_due();
        const std::int64_t left = until_ns - monotonic_ns();
        if (left <= 0) return;
        std::this_thread::sleep_for(std::chrono::nanoseconds(std::min<std::int64_t>(left, 100'000'000)));
    }
}

void Soak::inject(Fault& f) {
    f.pre_sim = sim_stats();
    f.pre_status = daemon_status();
    f.start_ns = monotonic_ns();
    switch (f.kind) {
        case Kind::slow_client: run_slow_client(f); break;
        case Kind::reconnect_clients: run_reconnecting_clients(f); break;
        case Kind::sighup: {
            const std::size_t ready = notify_->count("READY=1");
            ::kill(daemon_->pid, SIGHUP);
            const std::int64_t limit = monotonic_ns() + 10 * kSecondNs;
            while (notify_->count("READY=1") <= ready && monotonic_ns() < limit) wait_until(monotonic_ns() + 20'000'000);
            if (notify_->count("READY=1") <= ready) f.note = "no READY=1 within 10 s of SIGHUP; ";
            f.end_ns = monotonic_ns();
            break;
        }
        case Kind::daemon_pause:
            ::kill(daemon_->pid, SIGSTOP);
            wait_until(f.start_ns + std::int64_t{f.duration_ms} * 1'000'000);
            ::kill(daemon_->pid, SIGCONT);
            f.end_ns = monotonic_ns();
            break;
        default: {
            const std::string reply = sim_control(f.request);
            if (reply.rfind("ok", 0) != 0) {
                f.injected = false;
                f.note = "r2dsim refused '" + f.request + "': " + reply + "; ";
            }
            wait_until(f.start_ns + std::int64_t{f.duration_ms} * 1'000'000);
            if (!f.clear.empty()) {
                const std::string cleared = sim_control(f.clear);
                if (cleared.rfind("ok", 0) != 0) f.note += "'" + f.clear + "' refused: " + cleared + "; ";
            }
            f.end_ns = monotonic_ns();
        }
    }
}

/// A client that watches every scan but reads one message per `param` ms: its queue fills and
/// the daemon drops its oldest frames. Afterwards, what it missed (against the main client's
/// frames in the same span) must be exactly what its CLOUD headers' `dropped` says.
void Soak::run_slow_client(Fault& f) {
    std::vector<std::uint64_t> seqs;
    std::uint64_t dropped_first = 0, dropped_last = 0;
    std::string error;
    std::thread t([&] {
        try {
            std::optional<r2d::client::Connection> c = connect_when_listening(socket_, 5s);
            if (!c) throw std::runtime_error("cannot connect");
            r2d::client::WatchRequest w;
            w.scans = true;
            if (c->request(w).cls != "WATCH") throw std::runtime_error("WATCH refused");
            const std::int64_t end = f.start_ns + std::int64_t{f.duration_ms} * 1'000'000;
            while (monotonic_ns() < end) {
                const auto m = c->read_for(500ms);
                if (m && m->cls == "CLOUD" && m->cloud && m->cloud->header.kind == r2d::client::CloudKind::scan) {
                    if (seqs.empty()) dropped_first = m->cloud->header.dropped;
                    dropped_last = m->cloud->header.dropped;
                    seqs.push_back(m->cloud->header.first_scan);
                }
                std::this_thread::sleep_for(std::chrono::milliseconds(f.param));
            }
        } catch (const std::exception& e) {
            error = e.what();
        }
    });
    wait_until(f.start_ns + std::int64_t{f.duration_ms} * 1'000'000);
    t.join();
    f.end_ns = monotonic_ns();
    if (!error.empty() || seqs.size() < 2) {
        f.note = "slow client: " + (error.empty() ? std::to_string(seqs.size()) + " frames read" : error) + "; ";
        f.unexplained = !error.empty();
        return;
    }
    const std::set<std::uint64_t> got(seqs.begin(), seqs.end());
    std::size_t missing = 0, main_missing = 0;
    std::set<std::uint64_t> main_seen;
    {
        std::lock_guard lock(rec_.mutex);
        for (std::size_t i = 0; i < rec_.scan_seqs.size(); ++i) {
            const std::uint64_t q = rec_.scan_seqs[i];
            if (rec_.scan_arrival_ns[i] < f.start_ns - kSecondNs || q < seqs.front() || q > seqs.back()) continue;
            main_seen.insert(q);
            if (!got.count(q)) ++missing;
        }
    }
    for (const std::uint64_t q : got)
        if (!main_seen.count(q)) ++main_missing;
    const std::uint64_t reported = dropped_last - dropped_first;
    f.param = static_cast<int>(reported);
    f.note += "read " + std::to_string(seqs.size()) + " frames, missed " + std::to_string(missing) +
              ", the daemon reported " + std::to_string(reported) + " dropped";
    if (main_missing) f.note += ", " + std::to_string(main_missing) + " frames the main client lacks";
    f.note += "; ";
    f.unexplained = missing != reported || main_missing != 0;
}

/// Clients that connect, subscribe (or not), read a little, and leave, some in the middle of a
/// frame or of a request line; afterwards the daemon must be back to the soak's own clients.
void Soak::run_reconnecting_clients(Fault& f) {
    std::mt19937_64 rng(f.seed);
    const int fds_before = fd_count(daemon_->pid);
    std::size_t connected = 0;
    for (int i = 0; i < f.param && !g_interrupted; ++i) {
        std::optional<r2d::client::Connection> c = connect_when_listening(socket_, 2s);
        if (!c) continue;
        ++connected;
        const int how = std::uniform_int_distribution<int>(0, 4)(rng);
        try {
            r2d::client::WatchRequest w;
            w.scans = how != 1;
            w.sweeps = how == 1 || how == 2;
            w.events = how == 3;
            if (how == 4) c->send_raw("{\"class\":\"WAT");  // leaves in the middle of a request
            else c->send(r2d::client::to_json(w));
            const int reads = std::uniform_int_distribution<int>(0, 3)(rng);
            for (int r = 0; r < reads; ++r) (void)c->read_for(300ms);
        } catch (const r2d::client::ClientError&) {
        }
        sample_if_due();
    }
    f.end_ns = monotonic_ns();
    // The daemon notices each close as its next read or write fails: give it a moment.
    std::size_t clients = 0;
    for (int i = 0; i < 50; ++i) {
        const json st = daemon_status();
        clients = st.is_object() ? st.value("clients", std::size_t{0}) : 0;
        if (clients == persistent_clients_) break;
        wait_until(monotonic_ns() + 100'000'000);
    }
    const int fds_after = fd_count(daemon_->pid);
    f.note += std::to_string(connected) + " connections; clients afterwards " + std::to_string(clients) + " (soak's own " +
              std::to_string(persistent_clients_) + "), daemon fds " + std::to_string(fds_before) + " -> " +
              std::to_string(fds_after) + "; ";
    if (clients != persistent_clients_) f.unexplained = true;
}

/// Waits until the daemon is whole again for settle_s in a row (a fault's effect may show only after
/// its end: a stall is noticed when the read times out); the recovery time runs from the
/// fault's end to the start of that stretch.
void Soak::await_recovery(Fault& f) {
    const auto kSettleNs = static_cast<std::int64_t>(o_.settle_s * 1e9);
    const std::int64_t bound = f.end_ns + static_cast<std::int64_t>(o_.recovery_bound_s * 1e9);
    std::int64_t healthy_since = 0;
    std::string why;
    for (;;) {
        const std::int64_t now = monotonic_ns();
        if (healthy(daemon_status(), f.end_ns, &why)) {
            if (!healthy_since) healthy_since = now;
            if (now - healthy_since >= kSettleNs) break;
        } else {
            healthy_since = 0;
        }
        if (now > bound + kSettleNs && !healthy_since) {
            f.note += "not whole " + std::to_string(o_.recovery_bound_s) + " s after the fault (" + why + "); ";
            // Wait on (up to 5 min), so that the next fault is not blamed for this one.
            if (now > bound + 300 * kSecondNs) {
                fatal_ = std::string("the daemon did not recover from ") + name_of(f.kind) + " within 5 min: " + why;
                break;
            }
        }
        if (g_interrupted || !fatal_.empty()) break;
        wait_until(now + 100'000'000);
    }
    f.healthy_ns = healthy_since;
    f.recovered = healthy_since && healthy_since <= bound;
    f.recovery_s = healthy_since ? std::max(0.0, seconds_between(f.end_ns, healthy_since)) : std::nan("");
    {
        std::lock_guard lock(rec_.mutex);
        for (const auto& [ns, e] : rec_.device_events)
            if (ns >= f.start_ns && e.contains("state") && e.value("state", "") != "streaming" && e.value("state", "") != "ready")
                f.left_state = true;
    }
    f.post_sim = sim_stats();
    f.post_status = daemon_status();
}

/// Ends the run so that every counter is final: r2dsim stops sending (a stall), the daemon and
/// the clients read what is in flight, then both sides' counters are taken.
void Soak::snapshot_at_end() {
    end_snapshot_ns_ = monotonic_ns();  // the stall below cuts the sweep in progress: not a loss
    (void)sim_control("stall 4000");
    (void)sim_control("ptu stall 4000");
    wait_until(monotonic_ns() + 1500'000'000);
    end_sim_stats_ = sim_stats();
    end_status_ = daemon_status();
    sample_if_due();
}

/// The report so far, over the final one's files, so that a run that is killed (a machine or a
/// session that ends) leaves its figures. Its counters are read without stalling r2dsim.
void Soak::write_interim_if_due() {
    if (next_interim_ns_ == 0 || monotonic_ns() < next_interim_ns_) return;
    next_interim_ns_ += static_cast<std::int64_t>(o_.interim_s * 1e9);
    end_sim_stats_ = sim_stats();
    end_status_ = daemon_status();
    interim_ = true;
    (void)write_report();
    interim_ = false;
}

int Soak::run() {
    start_rig();
    const std::int64_t started = monotonic_ns();
    next_sample_ns_ = started;
    // Warm-up: both devices up and scans flowing, then warmup_s more.
    std::string why;
    while (!healthy(daemon_status(), started, &why)) {
        if (monotonic_ns() - started > 60 * kSecondNs) throw std::runtime_error("the rig is not streaming after 60 s: " + why);
        wait_until(monotonic_ns() + 200'000'000);
        if (!fatal_.empty()) throw std::runtime_error(fatal_);
    }
    wait_until(monotonic_ns() + static_cast<std::int64_t>(o_.warmup_s * 1e9));
    t0_ns_ = monotonic_ns();
    std::printf("soak: streaming after %.1f s; %.0f s with a fault every %.0f s on average (seed %llu), logs in %s\n",
                seconds_between(started, t0_ns_) - o_.warmup_s, o_.duration_s, o_.fault_interval_s,
                static_cast<unsigned long long>(o_.seed), dir_.c_str());
    std::fflush(stdout);
    const std::int64_t end_ns = t0_ns_ + static_cast<std::int64_t>(o_.duration_s * 1e9);
    next_interim_ns_ = o_.interim_s > 0 ? t0_ns_ + static_cast<std::int64_t>(o_.interim_s * 1e9) : 0;
    std::exponential_distribution<double> gap(1.0 / o_.fault_interval_s);
    while (!g_interrupted && fatal_.empty()) {
        const double wait_s = std::max(o_.min_gap_s, gap(rng_));
        if (deck_.empty()) {
            deck_.assign(std::begin(kAllKinds), std::end(kAllKinds));
            std::shuffle(deck_.begin(), deck_.end(), rng_);
        }
        Fault f = draw_fault(rng_, deck_.back(), o_.max_fault_ms);
        deck_.pop_back();
        const std::int64_t at = monotonic_ns() + static_cast<std::int64_t>(wait_s * 1e9);
        if (at + std::int64_t{f.duration_ms} * 1'000'000 >= end_ns) {  // no fault runs past the end
            wait_until(end_ns);
            break;
        }
        wait_until(at);
        if (g_interrupted || !fatal_.empty()) break;
        inject(f);
        await_recovery(f);
        std::printf("  t=%7.1f s  %-20s %-44s %s %s%s\n", seconds_between(t0_ns_, f.start_ns), name_of(f.kind), f.request.c_str(),
                    f.recovered ? "recovered in" : "NOT RECOVERED", f.recovered ? (std::to_string(f.recovery_s).substr(0, 5) + " s").c_str() : "",
                    f.note.empty() ? "" : ("  (" + f.note + ")").c_str());
        std::fflush(stdout);
        faults_.push_back(std::move(f));
        write_interim_if_due();
    }
    if (fatal_.empty()) snapshot_at_end();
    main_client_.reset();
    sweep_client_.reset();
    status_conn_.reset();
    const int daemon_end = daemon_->stop();
    sim_->stop();
    if (!(WIFEXITED(daemon_end) && WEXITSTATUS(daemon_end) == 0) && fatal_.empty())
        fatal_ = "r2dlidard did not exit 0 on SIGTERM (wait status " + std::to_string(daemon_end) + ")";
    return write_report();
}

std::uint64_t lidar_counter(const json& status, const char* name) {
    const json* d = device_of(status, "lidar");
    return d ? u64(*d, {"counters", name}) : 0;
}

/// Blocks the LIDAR driver refused: damaged on the way, or a repeated (frozen) stamp.
std::uint64_t driver_refused(const json& status) {
    return lidar_counter(status, "dropped_checksum") + lidar_counter(status, "dropped_malformed") +
           lidar_counter(status, "dropped_truncated") + lidar_counter(status, "stuck_stamps");
}

/// Scans r2dsim's faults destroyed on their way (each is a block the daemon must refuse).
std::uint64_t sim_destroyed(const json& sim) {
    return u64(sim, {"scans_corrupted"}) + u64(sim, {"scans_damaged_by_drop"}) + u64(sim, {"scans_truncated"}) +
           u64(sim, {"scans_missing_empty_line"});
}

std::string fmt(const char* format, double v) {
    if (std::isnan(v)) return "–";
    char buf[64];
    std::snprintf(buf, sizeof buf, format, v);
    return buf;
}

/// The loss ledger: each line is a count the run must explain, with its explanation; returns
/// the number of unexplained lines.
std::size_t write_ledger(std::ostream& md, const json& sim, const json& st, std::size_t received, std::uint64_t main_dropped) {
    const std::uint64_t sent = u64(sim, {"scans_sent"}), ok = lidar_counter(st, "scans");
    const std::uint64_t damaged = lidar_counter(st, "dropped_checksum") + lidar_counter(st, "dropped_malformed") +
                                  lidar_counter(st, "dropped_truncated");
    const std::uint64_t stuck = lidar_counter(st, "stuck_stamps");
    const std::uint64_t in = u64(st, {"capture", "scans"}), published = u64(st, {"capture", "scans_published"});
    const std::uint64_t pan_misses = u64(st, {"capture", "pan_misses"});
    const std::uint64_t tilt_unknown = u64(st, {"capture", "scans_tilt_unknown"});
    struct Line {
        std::string what;
        std::int64_t lost;
        std::int64_t explained;
        std::string by;
    };
    const std::vector<Line> lines{
        {"blocks r2dsim sent (" + std::to_string(sent) + ") the LIDAR driver did not deliver (" + std::to_string(ok) + ")",
         static_cast<std::int64_t>(sent - ok), static_cast<std::int64_t>(sim_destroyed(sim) + stuck),
         "r2dsim's corrupted + damaged by drop + truncated (" + std::to_string(sim_destroyed(sim)) +
             "), the driver's refusals of a repeated stamp (frozen timer, " + std::to_string(stuck) + ")"},
        {"scans decoded that the capture did not take in (" + std::to_string(in) + ")", static_cast<std::int64_t>(ok - in), 0, "—"},
        {"scans taken in that were not published (" + std::to_string(published) + ")", static_cast<std::int64_t>(in - published),
         static_cast<std::int64_t>(pan_misses + tilt_unknown),
         "pan misses (no pan estimate for the scan: " + std::to_string(pan_misses) +
             "), scans taken while the tilt moved with no reading to place them (" + std::to_string(tilt_unknown) + ")"},
        {"scans published that the main client neither received (" + std::to_string(received) + ") nor was told were dropped",
         static_cast<std::int64_t>(published) - static_cast<std::int64_t>(received) - static_cast<std::int64_t>(main_dropped),
         0, "its CLOUD headers' `dropped` (" + std::to_string(main_dropped) + ")"},
    };
    md << "| loss | count | explained | by | unexplained |\n|---|---:|---:|---|---:|\n";
    std::size_t bad = 0;
    for (const Line& l : lines) {
        const std::int64_t rest = l.lost - l.explained;
        if (rest != 0) ++bad;
        md << "| " << l.what << " | " << l.lost << " | " << l.explained << " | " << l.by << " | " << (rest ? "**" + std::to_string(rest) + "**" : "0") << " |\n";
    }
    // A drop that takes a block's final LF joins it to the next one: the driver refuses both as
    // one malformed block (the stamps' gap still counts both in missed_scans).
    const std::uint64_t destroyed = sim_destroyed(sim), by_drop = u64(sim, {"scans_damaged_by_drop"});
    const bool counted = damaged <= destroyed && destroyed - damaged <= by_drop;
    if (!counted) ++bad;
    md << "\nThe driver counted " << damaged << " damaged blocks (bad checksum, malformed, truncated) of the " << destroyed
       << " r2dsim damaged" << (damaged < destroyed ? " (" + std::to_string(destroyed - damaged) +
                                                         " joined to a neighbour by a dropped LF and refused with it)" : "")
       << (counted ? "" : ": **more than a drop can join, or more than were damaged**") << ".\n";
    md << "\nNot sent at all (the device's own gaps, not losses): " << u64(sim, {"scans_stalled"}) << " blocks discarded in stalls, "
       << u64(sim, {"hw_fault_blocks"}) << " hardware-fault blocks, " << u64(sim, {"unplugs"}) << " unplugs (no scans while "
       << "unplugged or re-handshaking); the driver counted " << lidar_counter(st, "missed_scans") << " missed scans (sequence gaps), "
       << lidar_counter(st, "timeouts") << " timeouts, " << lidar_counter(st, "connection_losses") << " connection losses, "
       << lidar_counter(st, "reconnects") << " reconnects, " << lidar_counter(st, "garbage") << " garbage errors.\n\n";
    return bad;
}

/// Medians of a sample field in the first and the last `window_s` of the run, and its slope per
/// hour over the whole run.
struct Trend {
    double first = 0, last = 0, per_hour = 0;
};
Trend trend(const std::vector<Sample>& samples, std::int64_t t0_ns, double window_s, const std::function<double(const Sample&)>& get) {
    std::vector<double> x, y, first, last;
    const std::int64_t end_ns = samples.empty() ? t0_ns : samples.back().ns;
    for (const Sample& s : samples) {
        if (s.ns < t0_ns) continue;
        x.push_back(seconds_between(t0_ns, s.ns) / 3600.0);
        y.push_back(get(s));
        if (seconds_between(t0_ns, s.ns) <= window_s) first.push_back(get(s));
        if (seconds_between(s.ns, end_ns) <= window_s) last.push_back(get(s));
    }
    return {median(first), median(last), slope(x, y)};
}

/// The markdown table per time bucket.
void write_buckets(std::ostream& md, const Options& o, std::int64_t t0, const std::vector<Fault>& faults,
                   const std::vector<Sample>& samples, Record& rec) {
    const std::int64_t bucket_ns = static_cast<std::int64_t>(o.bucket_s * 1e9);
    const std::int64_t end = samples.empty() ? t0 : samples.back().ns;
    const std::size_t n = static_cast<std::size_t>(std::max<std::int64_t>(1, (end - t0 + bucket_ns - 1) / bucket_ns));
    md << "| from (h:mm:ss) | faults | recovered | recovery p50 / max s | sweeps complete | incomplete | scan frames | latency p50 / p99 / max ms | "
          "r2dlidard RSS median / peak MiB | fds | CPU % | r2dsim RSS median / peak MiB | fds | CPU % |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n";
    std::lock_guard lock(rec.mutex);
    auto row = [&](const std::string& label, std::int64_t a, std::int64_t b) {
        std::size_t nf = 0, nr = 0;
        std::vector<std::int64_t> rec_ns;
        for (const Fault& f : faults)
            if (f.start_ns >= a && f.start_ns < b) {
                ++nf;
                if (f.recovered) {
                    ++nr;
                    rec_ns.push_back(static_cast<std::int64_t>(f.recovery_s * 1e9));
                }
            }
        std::size_t sc = 0, si = 0, frames = 0;
        for (const SweepEvent& e : rec.sweeps)
            if (e.ns >= a && e.ns < b) (e.complete ? sc : si)++;
        std::vector<std::int64_t> lat;
        for (std::size_t i = 0; i < rec.scan_arrival_ns.size(); ++i)
            if (rec.scan_arrival_ns[i] >= a && rec.scan_arrival_ns[i] < b) {
                ++frames;
                if (rec.latency_ns[i] >= 0) lat.push_back(rec.latency_ns[i]);
            }
        std::vector<double> drss, dfd, srss, sfd;
        double dpeak = std::nan(""), speak = std::nan("");
        const Sample* s0 = nullptr;
        const Sample* s1 = nullptr;
        for (const Sample& s : samples) {
            if (s.ns < a || s.ns >= b) continue;
            if (!s0) s0 = &s;
            s1 = &s;
            drss.push_back(s.daemon_rss_mib);
            dfd.push_back(s.daemon_fds);
            srss.push_back(s.sim_rss_mib);
            sfd.push_back(s.sim_fds);
            if (s.daemon_peak_mib >= 0) dpeak = std::isnan(dpeak) ? s.daemon_peak_mib : std::max(dpeak, s.daemon_peak_mib);
            if (s.sim_peak_mib >= 0) speak = std::isnan(speak) ? s.sim_peak_mib : std::max(speak, s.sim_peak_mib);
        }
        const double span = s0 && s1 != s0 ? seconds_between(s0->ns, s1->ns) : std::nan("");
        const double dcpu = s0 ? 100.0 * (s1->daemon_cpu_s - s0->daemon_cpu_s) / span : std::nan("");
        const double scpu = s0 ? 100.0 * (s1->sim_cpu_s - s0->sim_cpu_s) / span : std::nan("");
        const double max_rec = rec_ns.empty() ? std::nan("") : *std::max_element(rec_ns.begin(), rec_ns.end()) * 1e-9;
        const double max_lat = lat.empty() ? std::nan("") : *std::max_element(lat.begin(), lat.end()) * 1e-6;
        md << "| " << label << " | " << nf << " | " << nr << " | " << fmt("%.2f", percentile_ms(rec_ns, 0.5) * 1e-3) << " / "
           << fmt("%.2f", max_rec) << " | " << sc << " | " << si << " | " << frames << " | " << fmt("%.2f", percentile_ms(lat, 0.5))
           << " / " << fmt("%.2f", percentile_ms(lat, 0.99)) << " / " << fmt("%.2f", max_lat) << " | " << fmt("%.1f", median(drss))
           << " / " << fmt("%.1f", dpeak) << " | " << fmt("%.0f", median(dfd)) << " | " << fmt("%.2f", dcpu) << " | "
           << fmt("%.1f", median(srss)) << " / " << fmt("%.1f", speak) << " | "
           << fmt("%.0f", median(sfd)) << " | " << fmt("%.2f", scpu) << " |\n";
    };
    for (std::size_t b = 0; b < n; ++b) {
        const std::int64_t a = t0 + static_cast<std::int64_t>(b) * bucket_ns;
        char label[32];
        const auto sec = static_cast<long long>((a - t0) / kSecondNs);
        std::snprintf(label, sizeof label, "%lld:%02lld:%02lld", sec / 3600, sec / 60 % 60, sec % 60);
        row(label, a, b + 1 == n ? std::numeric_limits<std::int64_t>::max() : a + bucket_ns);
    }
    row("**total**", t0, std::numeric_limits<std::int64_t>::max());
}

/// Per fault kind: how many, recovered, recovery times, and what each cost.
void write_kinds(std::ostream& md, const std::vector<Fault>& faults) {
    md << "| fault | injected | recovered | recovery p50 / max s | a device left its state | sweeps cut | blocks lost "
          "| refused by the driver | destroyed by r2dsim | unexplained by the check |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n";
    for (const Kind k : kAllKinds) {
        std::size_t n = 0, r = 0, left = 0, unexplained = 0;
        std::int64_t cut = 0, lost = 0, destroyed = 0, refused = 0;
        std::vector<std::int64_t> ns;
        for (const Fault& f : faults) {
            if (f.kind != k) continue;
            ++n;
            if (f.recovered) {
                ++r;
                ns.push_back(static_cast<std::int64_t>(f.recovery_s * 1e9));
            }
            if (f.left_state) ++left;
            if (f.unexplained) ++unexplained;
            cut += static_cast<std::int64_t>(u64(f.post_status, {"capture", "sweeps_incomplete"}) - u64(f.pre_status, {"capture", "sweeps_incomplete"}));
            lost += static_cast<std::int64_t>((u64(f.post_sim, {"scans_sent"}) - u64(f.pre_sim, {"scans_sent"})) -
                                              (lidar_counter(f.post_status, "scans") - lidar_counter(f.pre_status, "scans")));
            destroyed += static_cast<std::int64_t>(sim_destroyed(f.post_sim) - sim_destroyed(f.pre_sim));
            refused += static_cast<std::int64_t>(driver_refused(f.post_status) - driver_refused(f.pre_status));
        }
        if (n == 0) {
            md << "| " << name_of(k) << " | 0 | | | | | | | | |\n";
            continue;
        }
        const double max_s = ns.empty() ? std::nan("") : *std::max_element(ns.begin(), ns.end()) * 1e-9;
        md << "| " << name_of(k) << " | " << n << " | " << r << (r < n ? " **" + std::to_string(n - r) + " not**" : "") << " | "
           << fmt("%.2f", percentile_ms(ns, 0.5) * 1e-3) << " / " << fmt("%.2f", max_s) << " | " << left << " | " << cut << " | " << lost
           << " | " << refused << " | " << destroyed << " | " << (unexplained ? "**" + std::to_string(unexplained) + "**" : "0") << " |\n";
    }
    md << "\nBlocks lost and destroyed are counted between the counters just before the fault and after its recovery "
          "(±1 each for a scan in flight when they were read); the ledger below is exact.\n\n";
}

void write_series(const std::string& path, const std::vector<Sample>& samples, std::int64_t t0) {
    std::ofstream csv(path);
    csv << "t_s,daemon_rss_mib,daemon_fds,daemon_cpu_pct,sim_rss_mib,sim_fds,sim_cpu_pct,scan_frames,faults,daemon_peak_rss_mib,"
           "sim_peak_rss_mib\n";
    for (std::size_t i = 0; i < samples.size(); ++i) {
        const Sample& s = samples[i];
        const Sample& p = samples[i ? i - 1 : 0];
        const double dt = seconds_between(p.ns, s.ns);
        csv << fmt("%.1f", seconds_between(t0, s.ns)) << ',' << fmt("%.2f", s.daemon_rss_mib) << ',' << s.daemon_fds << ','
            << (dt > 0 ? fmt("%.2f", 100.0 * (s.daemon_cpu_s - p.daemon_cpu_s) / dt) : "") << ',' << fmt("%.2f", s.sim_rss_mib) << ','
            << s.sim_fds << ',' << (dt > 0 ? fmt("%.2f", 100.0 * (s.sim_cpu_s - p.sim_cpu_s) / dt) : "") << ',' << s.scans_received << ','
            << s.faults << ',' << fmt("%.2f", s.daemon_peak_mib) << ',' << fmt("%.2f", s.sim_peak_mib) << '\n';
    }
}

/// Every counter that moved between the snapshots before a fault and after its recovery.
json deltas(const Fault& f) {
    json out = json::object();
    auto diff = [&](const std::string& name, const json& a, const json& b) {
        if (!a.is_object() || !b.is_object()) return;
        for (auto it = b.begin(); it != b.end(); ++it)
            if (it->is_number_unsigned() && a.contains(it.key()) && a.at(it.key()).is_number_unsigned() &&
                it->get<std::uint64_t>() != a.at(it.key()).get<std::uint64_t>())
                out[name][it.key()] = static_cast<std::int64_t>(it->get<std::uint64_t>() - a.at(it.key()).get<std::uint64_t>());
    };
    diff("sim", f.pre_sim, f.post_sim);
    if (f.pre_sim.is_object() && f.post_sim.is_object() && f.pre_sim.contains("ptu") && f.post_sim.contains("ptu"))
        diff("sim_ptu", f.pre_sim.at("ptu"), f.post_sim.at("ptu"));
    for (const char* dev : {"lidar", "ptu"}) {
        const json* a = device_of(f.pre_status, dev);
        const json* b = device_of(f.post_status, dev);
        if (a && b && a->contains("counters") && b->contains("counters")) diff(dev, a->at("counters"), b->at("counters"));
    }
    auto member = [](const json& j, const char* key) { return j.is_object() && j.contains(key) ? j.at(key) : json(); };
    diff("capture", member(f.pre_status, "capture"), member(f.post_status, "capture"));
    return out;
}

void write_faults_json(const std::string& path, const std::vector<Fault>& faults, std::int64_t t0) {
    json all = json::array();
    for (const Fault& f : faults)
        all.push_back({{"t_s", seconds_between(t0, f.start_ns)}, {"kind", name_of(f.kind)}, {"request", f.request},
                       {"duration_ms", f.duration_ms}, {"injected", f.injected}, {"recovered", f.recovered},
                       {"recovery_s", std::isnan(f.recovery_s) ? json() : json(f.recovery_s)}, {"left_state", f.left_state},
                       {"unexplained", f.unexplained}, {"note", f.note}, {"deltas", deltas(f)}});
    std::ofstream(path) << all.dump(1) << "\n";
}

int Soak::write_report() {
    const std::string base = o_.report.size() > 3 && o_.report.ends_with(".md") ? o_.report.substr(0, o_.report.size() - 3) : o_.report;
    const std::string series = o_.series.empty() ? base + ".csv" : o_.series;
    write_series(series, samples_, t0_ns_);
    write_faults_json(base + ".faults.json", faults_, t0_ns_);
    std::ostringstream md;
    const double wall_s = samples_.empty() ? 0.0 : seconds_between(t0_ns_, samples_.back().ns);
    md << "# r2dlidard soak\n\n" << fmt("%.0f", wall_s) << " s (" << fmt("%.2f", wall_s / 3600.0) << " h) after a "
       << fmt("%.0f", o_.warmup_s) << " s warm-up; seed " << o_.seed << ", a fault every " << fmt("%.0f", o_.fault_interval_s)
       << " s on average (exponential, at least " << fmt("%.0f", o_.min_gap_s) << " s apart), recovery bound "
       << fmt("%.0f", o_.recovery_bound_s) << " s; capture at " << fmt("%.0f", o_.speed_deg_s) << " deg/s (ME scans, 40 Hz); build "
       << R2D_BUILD_TYPE << ", " << std::thread::hardware_concurrency() << " hardware threads, load average at the end "
       << load_average() << "; r2dsim at " << sim_priority_ << ".\n\n";
    if (interim_)
        md << "**Interim report: the run goes on (planned " << fmt("%.0f", o_.duration_s) << " s). r2dsim was not stalled before "
           << "its counters were read, so a block in flight may show in the ledger as one lost.**\n\n";
    if (!fatal_.empty()) md << "**The run stopped early: " << fatal_ << "**\n\n";
    if (g_interrupted) md << "**Interrupted (SIGINT/SIGTERM) before the planned end.**\n\n";
    md << "## Per " << fmt("%g", o_.bucket_s) << " s\n\n";
    write_buckets(md, o_, t0_ns_, faults_, samples_, rec_);
    md << "\nLatency: the daemon's read completing a scan's block (`received_ns`) to its CLOUD payload complete at the main "
          "client, as daemon_bench measures. CPU: utime+stime per wall second, % of one core.\n\n## Per fault kind\n\n";
    write_kinds(md, faults_);
    std::size_t unexplained = 0;
    md << "## Sweeps\n\n";
    unexplained += write_sweeps(md);
    write_host(md);
    md << "## Losses (whole run, exact: r2dsim stalled before the counters were read)\n\n";
    {
        std::lock_guard lock(rec_.mutex);
        unexplained += write_ledger(md, end_sim_stats_, end_status_, rec_.scan_seqs.size(), rec_.main_dropped);
        md << "Main client: " << rec_.main_reconnects << " reconnects; sweep client: " << rec_.halves.size() << " half sweeps ("
           << std::count_if(rec_.halves.begin(), rec_.halves.end(), [](const HalfSweep& h) { return !h.complete; })
           << " incomplete), " << rec_.sweep_client_dropped << " dropped for it, " << rec_.sweep_reconnects << " reconnects. "
           << "STATUS requests that failed: " << status_failures_ << ".\n\n";
        if (rec_.main_reconnects || rec_.sweep_reconnects) ++unexplained;
    }
    const bool growth = write_growth(md, wall_s);
    std::size_t unrecovered = 0, fault_unexplained = 0;
    for (const Fault& f : faults_) {
        if (!f.recovered) ++unrecovered;
        if (f.unexplained || !f.injected) ++fault_unexplained;
    }
    md << "## Every fault\n\n| t s | fault | request | recovered | recovery s | note |\n|---:|---|---|---|---:|---|\n";
    for (const Fault& f : faults_)
        md << "| " << fmt("%.1f", seconds_between(t0_ns_, f.start_ns)) << " | " << name_of(f.kind) << " | " << f.request << " | "
           << (f.recovered ? "yes" : "**no**") << " | " << fmt("%.2f", f.recovery_s) << " | " << (f.unexplained ? "**unexplained** " : "")
           << f.note << " |\n";
    const bool failed = !fatal_.empty() || unrecovered || unexplained || fault_unexplained || growth;
    md << "\n## Verdict" << (interim_ ? " so far" : "") << ": " << (failed ? "FAIL" : "PASS") << "\n\n" << faults_.size() << " faults, " << unrecovered
       << " not recovered, " << fault_unexplained << " with a loss their check does not explain, " << unexplained
       << " unexplained losses in the run's accounting" << (growth ? ", growth" : "") << ".\n";
    std::ofstream(o_.report) << md.str();
    if (interim_) return failed ? 1 : 0;
    std::cout << md.str() << std::flush;
    std::printf("\nreport %s, time series %s, faults %s.faults.json\n", o_.report.c_str(), series.c_str(), base.c_str());
    return failed ? 1 : 0;
}

/// When the test machine did not run r2dsim: no fault of the devices, but it cuts sweeps and
/// times the driver out as a silent device would.
void Soak::write_host(std::ostream& md) const {
    std::int64_t longest = 0;
    for (const HostStall& h : host_stalls_) longest = std::max(longest, h.late_ns);
    const auto cutting = std::count_if(host_stalls_.begin(), host_stalls_.end(), [](const HostStall& h) { return h.late_ns >= kHostStallCuts; });
    md << "## Host stalls of r2dsim\n\nr2dsim ran at " << sim_priority_ << ". Its device timer woke 50 ms or more late "
       << host_stalls_.size() << " times, " << cutting << " of them by " << kHostStallCuts / 1'000'000
       << " ms or more (only those can cut a sweep, and only those excuse one)"
       << (host_stalls_.empty() ? "." : "; the longest " + fmt("%.0f", longest * 1e-6) + " ms:");
    std::size_t shown = 0;
    for (const HostStall& h : host_stalls_) {
        if (h.end_ns < t0_ns_) continue;
        if (++shown > 40) {
            md << " ...";
            break;
        }
        md << " t=" << fmt("%.1f", seconds_between(t0_ns_, h.end_ns)) << " s " << fmt("%.0f", h.late_ns * 1e-6) << " ms;";
    }
    md << "\n\n";
}

/// Complete and incomplete sweeps and half sweeps; every incomplete one must fall within a
/// fault's window (from its start to a sweep period and 5 s after its recovery), or a host stall
/// of r2dsim's (the same grace), or follow an online bias decision that changed α (the tilt
/// moves to the new −α and cuts the sweep: the daemon's design). Returns the count of those that
/// do none of these.
std::size_t Soak::write_sweeps(std::ostream& md) {
    const double period_s = 360.0 / o_.speed_deg_s;
    const std::int64_t grace_ns = static_cast<std::int64_t>((period_s + 5.0) * 1e9);
    std::lock_guard lock(rec_.mutex);
    std::size_t by_bias = 0, by_host = 0;
    auto attributed = [&](std::int64_t ns) {
        const bool fault = std::any_of(faults_.begin(), faults_.end(), [&](const Fault& f) {
            const std::int64_t until = (f.healthy_ns ? f.healthy_ns : f.end_ns) + grace_ns;
            return ns >= f.start_ns && ns <= until;
        });
        if (fault) return true;
        const bool host = std::any_of(host_stalls_.begin(), host_stalls_.end(), [&](const HostStall& h) {
            return h.late_ns >= kHostStallCuts && ns >= h.end_ns - h.late_ns - kSecondNs && ns <= h.end_ns + grace_ns;
        });
        if (host) {
            ++by_host;
            return true;
        }
        const bool bias = std::any_of(rec_.tilt_changes_ns.begin(), rec_.tilt_changes_ns.end(),
                                      [&](std::int64_t b) { return ns >= b - kSecondNs && ns <= b + 5 * kSecondNs; });
        if (bias) ++by_bias;
        return bias;
    };
    std::size_t complete = 0, incomplete = 0, stray = 0, halves_bad = 0, halves_stray = 0;
    double lost_s = 0.0;
    std::map<std::string, std::size_t> reasons;
    std::int64_t prev = t0_ns_;
    std::string strays;
    for (const SweepEvent& e : rec_.sweeps) {
        if (e.ns < t0_ns_ || e.ns >= end_snapshot_ns_) continue;
        if (e.complete) ++complete;
        else {
            ++incomplete;
            lost_s += seconds_between(prev, e.ns);
            ++reasons[e.reason.substr(0, e.reason.find(':'))];
            if (!attributed(e.ns)) {
                ++stray;
                strays += " sweep " + std::to_string(e.id) + " at t=" + fmt("%.1f", seconds_between(t0_ns_, e.ns)) + " s (" + e.reason + ");";
            }
        }
        prev = e.ns;
    }
    for (const HalfSweep& h : rec_.halves) {
        if (h.ns < t0_ns_ || h.ns >= end_snapshot_ns_ || h.complete) continue;
        ++halves_bad;
        if (!attributed(h.ns)) {
            ++halves_stray;
            strays += " a half at t=" + fmt("%.1f", seconds_between(t0_ns_, h.ns)) + " s (" + h.reason + ");";
        }
    }
    const double wall_s = samples_.empty() ? 0.0 : seconds_between(t0_ns_, samples_.back().ns);
    md << "Sweep period " << fmt("%.1f", period_s) << " s. Complete 360° sweeps: **" << complete << "** of " << fmt("%.1f", wall_s / period_s)
       << " in the wall time without faults; " << incomplete << " incomplete, spanning " << fmt("%.0f", lost_s)
       << " s, so " << fmt("%.1f", (wall_s - lost_s) / period_s) << " expected given the faults. Half sweeps marked incomplete: "
       << halves_bad << ". Incomplete (sweeps and halves) after a BIAS decision that moved the tilt: " << by_bias
       << " (of " << rec_.tilt_changes_ns.size() << " such decisions). Incomplete within a host stall of r2dsim (below) and outside every fault: "
       << by_host << ". Incomplete outside every fault's window: **" << stray + halves_stray << "**" << (strays.empty() ? "" : ":" + strays)
       << "\n\nReasons:";
    for (const auto& [r, n] : reasons) md << " `" << r << "` " << n << ";";
    md << "\n\n";
    return stray + halves_stray;
}

/// The largest peak RSS of each `window_s` from t0 on, as samples (at the window's last
/// sample) whose peak fields hold the window's maxima. A leak raises every window's peak; the
/// sweep cycle and the faults do not.
std::vector<Sample> window_peaks(const std::vector<Sample>& samples, std::int64_t t0_ns, double window_s) {
    std::vector<Sample> out;
    const auto window_ns = static_cast<std::int64_t>(window_s * 1e9);
    for (const Sample& s : samples) {
        if (s.ns <= t0_ns || s.daemon_peak_mib < 0 || s.sim_peak_mib < 0) continue;
        const std::int64_t w = (s.ns - t0_ns - 1) / window_ns;
        if (out.empty() || (out.back().ns - t0_ns - 1) / window_ns != w) {
            out.push_back(s);
            continue;
        }
        Sample& m = out.back();
        m.ns = s.ns;
        m.daemon_peak_mib = std::max(m.daemon_peak_mib, s.daemon_peak_mib);
        m.sim_peak_mib = std::max(m.sim_peak_mib, s.sim_peak_mib);
    }
    return out;
}

/// RSS and open fds of both processes: the first and the last window's medians and the slope
/// per hour; judged only on runs of an hour or more (a short run still fills its caches). Memory
/// is judged on the peak RSS of each minute; the RSS of the moment is shown, not judged.
bool Soak::write_growth(std::ostream& md, double wall_s) {
    const double window_s = std::min(3600.0, wall_s / 4.0);
    const bool judged = wall_s >= 3600.0;
    const std::vector<Sample> peaks = window_peaks(samples_, t0_ns_, 60.0);
    const bool have_peaks = peaks.size() >= 4;
    const bool peaks_readable = std::any_of(samples_.begin(), samples_.end(), [](const Sample& s) { return s.daemon_peak_mib >= 0; });
    struct Item {
        std::string what;
        const std::vector<Sample>* from;
        std::function<double(const Sample&)> get;
        double slope_bound, step_bound;
        bool judged;
    };
    const std::vector<Item> items{
        {"r2dlidard peak RSS per minute MiB", &peaks, [](const Sample& s) { return s.daemon_peak_mib; }, 1.0, 1.0, have_peaks},
        {"r2dlidard RSS MiB (of the moment: follows the sweep cycle)", &samples_, [](const Sample& s) { return s.daemon_rss_mib; }, 1.0,
         1.0, !have_peaks},
        {"r2dlidard open fds", &samples_, [](const Sample& s) { return s.daemon_fds; }, 0.5, 0.5, true},
        {"r2dsim peak RSS per minute MiB", &peaks, [](const Sample& s) { return s.sim_peak_mib; }, 1.0, 1.0, have_peaks},
        {"r2dsim RSS MiB (of the moment)", &samples_, [](const Sample& s) { return s.sim_rss_mib; }, 1.0, 1.0, !have_peaks},
        {"r2dsim open fds", &samples_, [](const Sample& s) { return s.sim_fds; }, 0.5, 0.5, true},
    };
    md << "## Growth\n\nMedians of the first and the last " << fmt("%.0f", window_s / 60.0) << " min, and the least-squares slope over the run"
       << (judged ? "" : " (not judged: the run is shorter than an hour)") << ". Memory is judged on each minute's peak RSS (VmHWM, reset "
       << "through clear_refs after each sample)"
       << (have_peaks        ? ""
           : peaks_readable ? ": too few minutes here, so the RSS of the moment is judged"
                            : ", **not readable here (clear_refs refused): the RSS of the moment is judged**")
       << ".\n\n| quantity | first | last | slope per hour | verdict |\n|---|---:|---:|---:|---|\n";
    bool grows = false;
    for (const Item& it : items) {
        if (it.from == &peaks && !have_peaks) continue;
        const Trend t = trend(*it.from, t0_ns_, window_s, it.get);
        const bool g = t.per_hour > it.slope_bound && t.last - t.first > it.step_bound;
        const bool counts = judged && it.judged;
        if (counts && g) grows = true;
        md << "| " << it.what << " | " << fmt("%.2f", t.first) << " | " << fmt("%.2f", t.last) << " | " << fmt("%+.3f", t.per_hour) << " | "
           << (counts ? (g ? "**grows**" : "flat") : (g ? "rising (not judged)" : "flat (not judged)")) << " |\n";
    }
    md << "\nsd_notify: " << notify_->count("READY=1") << " READY=1, " << notify_->count("RELOADING=1") << " RELOADING=1, "
       << notify_->pings() << " watchdog pings (WATCHDOG_USEC 4 s), longest gap between pings " << fmt("%.2f", notify_->max_watchdog_gap_s())
       << " s.\n\n";
    if (notify_->max_watchdog_gap_s() > 4.0) {
        md << "**The watchdog would have fired** (a gap over WATCHDOG_USEC).\n\n";
        grows = true;  // a verdict failure like growth
    }
    return grows;
}

}  // namespace

int main(int argc, char** argv) {
    r2d::cli::App app{"r2dlidard on r2dsim for hours with faults on a seeded random schedule; a markdown report and a CSV time series"};
    Options o;
    std::string duration = "10m", bucket = "1h", interval = "60", interim = "30m";
    app.add_option("--duration", duration, "how long to run after the warm-up: 4h, 90m, 1h30m, 120s, or seconds")->capture_default_str();
    app.add_option("--seed", o.seed, "the schedule's seed (same seed, same faults in the same order)")->capture_default_str();
    app.add_option("--fault-interval-s", o.fault_interval_s, "mean time between faults, s (exponential)")->check(r2d::cli::range(1.0, 86400.0))->capture_default_str();
    app.add_option("--min-gap-s", o.min_gap_s, "at least this long between a recovery and the next fault, s")->check(r2d::cli::range(0.0, 3600.0))->capture_default_str();
    app.add_option("--recovery-bound-s", o.recovery_bound_s, "a fault not recovered within this is a failure, s")->check(r2d::cli::range(1.0, 3600.0))->capture_default_str();
    app.add_option("--settle-s", o.settle_s, "recovered: whole again for this long in a row, s")->check(r2d::cli::range(0.5, 60.0))->capture_default_str();
    app.add_option("--max-fault-ms", o.max_fault_ms, "cap on every fault's duration, ms (0: none; for short smokes)")->check(r2d::cli::range(0, 3600000))->capture_default_str();
    app.add_option("--bucket", bucket, "the report's table row length: 1h, 10m, 30s, ...")->capture_default_str();
    app.add_option("--interim", interim, "write the report so far this often (0: never), over the final report's files")->capture_default_str();
    app.add_option("--sample-s", o.sample_s, "/proc sampling period, s")->check(r2d::cli::range(0.5, 600.0))->capture_default_str();
    app.add_option("--speed-deg-s", o.speed_deg_s, "the continuous pan speed in capture")->check(r2d::cli::range(1.0, 75.0))->capture_default_str();
    app.add_option("--warmup-s", o.warmup_s, "streaming time before the run starts, s")->check(r2d::cli::range(0.0, 600.0))->capture_default_str();
    app.add_option("--report", o.report, "the markdown report; the CSV and the faults' JSON go beside it")->capture_default_str();
    app.add_option("--series", o.series, "the CSV time series (default: the report's name with .csv)");
    app.add_option("--keep", o.keep_dir, "work in this directory and keep the logs (default: a temporary one, removed)");
    if (const auto exit_code = app.parse(argc, argv)) return *exit_code;
    const auto d = parse_duration_s(duration);
    const auto b = parse_duration_s(bucket);
    const auto i = interim == "0" ? std::optional<double>(0.0) : parse_duration_s(interim);
    if (!d || !b || !i) {
        std::cerr << "soak: --duration, --bucket and --interim take e.g. 4h, 90m, 1h30m, 120s or seconds\n";
        return 2;
    }
    o.interim_s = *i;
    o.duration_s = *d;
    o.bucket_s = *b;

    fs::path dir;
    if (o.keep_dir.empty()) {
        std::string pattern = (fs::temp_directory_path() / "r2d-soak-XXXXXX").string();
        if (!::mkdtemp(pattern.data())) {
            std::cerr << "soak: mkdtemp failed\n";
            return 3;
        }
        dir = pattern;
    } else {
        dir = o.keep_dir;
        fs::create_directories(dir);
    }
    std::signal(SIGINT, on_interrupt);
    std::signal(SIGTERM, on_interrupt);
    std::signal(SIGPIPE, SIG_IGN);
    int rc = 3;
    try {
        Soak soak(o, dir);
        rc = soak.run();
    } catch (const std::exception& e) {
        std::fprintf(stderr, "soak: %s (logs in %s%s)\n", e.what(), dir.c_str(), o.keep_dir.empty() ? ", removed; use --keep DIR" : "");
        rc = 3;
    }
    std::error_code ec;
    if (o.keep_dir.empty() && rc != 3) fs::remove_all(dir, ec);
    else if (o.keep_dir.empty()) fs::remove_all(dir, ec);
    return rc;
}
