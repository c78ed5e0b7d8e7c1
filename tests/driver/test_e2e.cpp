// End to end: the real driver against the real simulator program (r2dsim), over a pty and over
// TCP. (a) a clean run of 1,000 scans equals the simulator's ground truth; (b) injected faults
// (1% corrupted checksums, garbage, hardware status, stalls, three unplug/re-plug cycles) are
// survived and counted exactly; (c) a recorded live session replays to the same decoded scans;
// (d) a matrix of plausible units (no reply latency or the real 25 ms reply grid, ceil or floor
// cluster counts, pty or TCP): each reaches streaming and delivers the truth.
#include "driver_harness.hpp"
#include "scripted_sensor.hpp"

#include "support/child_process.hpp"
#include "support/scan_truth.hpp"
#include "support/sim_process.hpp"

#include "r2d/transport/recorder.hpp"
#include "r2d/transport/replay.hpp"
#include "r2d/transport/serial.hpp"
#include "r2d/transport/tcp.hpp"

#include <boost/asio/executor_work_guard.hpp>
#include <boost/asio/post.hpp>
#include <boost/asio/steady_timer.hpp>
#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <fstream>
#include <limits>
#include <map>
#include <mutex>
#include <set>
#include <sstream>
#include <thread>

using namespace r2d;
using r2d::test::ScanRecord;
using r2d::test_support::ExitStatus;
using r2d::test_support::SimProcess;
using r2d::test_support::TruthScan;
using r2d::test::TempPath;
using utm30lx::State;
namespace asio = boost::asio;

namespace {

enum class Link { pty, tcp };

const char* link_name(Link l) { return l == Link::pty ? "pty" : "tcp"; }

/// The driver on its own io thread, collecting every scan; status() is read from the test thread.
class LiveDriver {
public:
    using Factory = std::function<std::unique_ptr<transport::Transport>(asio::io_context&)>;
    LiveDriver(const Factory& make, utm30lx::DriverOptions options)
        : work_(asio::make_work_guard(io_)),
          driver_(io_, make(io_), options, [this](const utm30lx::Scan& s) {
              std::lock_guard lock(mutex_);
              scans_.push_back(r2d::test::record_of(s));
          }) {
        driver_.start();
        thread_ = std::thread([this] { io_.run(); });
    }
    ~LiveDriver() { stop(); }
    LiveDriver(const LiveDriver&) = delete;
    LiveDriver& operator=(const LiveDriver&) = delete;

    void stop() {
        if (!thread_.joinable()) return;
        asio::post(io_, [this] { driver_.stop(); });
        std::this_thread::sleep_for(std::chrono::milliseconds(200));  // let the QT go out
        work_.reset();
        io_.stop();
        thread_.join();
    }
    [[nodiscard]] utm30lx::Status status() const { return driver_.status(); }
    [[nodiscard]] std::vector<ScanRecord> scans() const {
        std::lock_guard lock(mutex_);
        return scans_;
    }
    /// Polls `pred(status)` every 20 ms for at most `limit`.
    bool wait(const std::function<bool(const utm30lx::Status&)>& pred, std::chrono::milliseconds limit) const {
        const auto end = std::chrono::steady_clock::now() + limit;
        while (std::chrono::steady_clock::now() < end) {
            if (pred(status())) return true;
            std::this_thread::sleep_for(std::chrono::milliseconds(20));
        }
        return pred(status());
    }
    bool wait_scans(std::uint64_t n, std::chrono::milliseconds limit) const {
        return wait([n](const utm30lx::Status& s) { return s.counters.scans_ok >= n; }, limit);
    }
    /// Blocks the driver's thread for `d`, as when the process is stopped or starved of CPU:
    /// the device goes on sending into the socket meanwhile. The pause is a timer that falls
    /// due while the thread is busy for 30 ms, longer than the driver's 20 ms watchdog tick: the
    /// tick falls due too, after it, and so runs after the pause and before the event loop
    /// looks at the socket again (the order a stopped process finds when it runs again).
    void pause(std::chrono::milliseconds d) {
        asio::post(io_, [this, d] {
            auto timer = std::make_shared<asio::steady_timer>(io_, std::chrono::milliseconds(1));
            timer->async_wait([timer, d](const boost::system::error_code&) { std::this_thread::sleep_for(d); });
            std::this_thread::sleep_for(std::chrono::milliseconds(30));
        });
    }

private:
    asio::io_context io_;
    asio::executor_work_guard<asio::io_context::executor_type> work_;
    utm30lx::Utm30lxDriver driver_;
    mutable std::mutex mutex_;
    std::vector<ScanRecord> scans_;
    std::thread thread_;
};

/// Files of one simulator run.
struct SimRun {
    TempPath pty{"r2d-e2e-pty"};
    TempPath control{"r2d-e2e-ctl"};
    TempPath truth{"r2d-e2e-truth"};
    std::unique_ptr<SimProcess> sim;

    SimRun(Link link, unsigned seed, const std::string& config = R2D_SOURCE_DIR "/config/sim/utm30lx-room.toml") {
        std::vector<std::string> args{"--config", config,
                                      "--seed", std::to_string(seed), "--control", control.str(),
                                      "--scan-truth", truth.str(), "--log-level", "warn"};
        if (link == Link::pty) {
            args.insert(args.end(), {"--pty", pty.str(), "--no-tcp"});
        } else {
            args.insert(args.end(), {"--tcp", "127.0.0.1:0"});
        }
        sim = std::make_unique<SimProcess>(R2DSIM_PATH, args);
    }

    LiveDriver::Factory transport(Link link, const std::string& record_path = {}) const {
        const std::string port = link == Link::tcp ? std::to_string(sim->ready().tcp_port) : std::string();
        const std::string path = pty.str();
        return [link, port, path, record_path](asio::io_context& io) -> std::unique_ptr<transport::Transport> {
            std::unique_ptr<transport::Transport> t;
            if (link == Link::pty) t = std::make_unique<transport::SerialTransport>(io, path);
            else t = std::make_unique<transport::TcpTransport>(io, "127.0.0.1", port);
            if (!record_path.empty()) t = std::make_unique<transport::Recorder>(std::move(t), record_path);
            return t;
        };
    }
};

/// The truth file holds the values as sent (int64); the driver decodes them to uint32.
std::vector<std::uint32_t> as_u32(const std::vector<std::int64_t>& values) {
    return {values.begin(), values.end()};
}
std::uint32_t stamp_of(const TruthScan& b) { return static_cast<std::uint32_t>(b.timestamp_ms); }

utm30lx::DriverOptions e2e_options() {
    utm30lx::DriverOptions o;
    o.scan_command = scip::Command::me;
    // Generous timeouts: the test machine may be loaded (ctest -j2 on 2 cores).
    o.stream_timeout = std::chrono::milliseconds(1000);
    o.request_timeout = std::chrono::milliseconds(1000);
    o.clock_period = std::chrono::milliseconds(5000);
    o.backoff_initial = std::chrono::milliseconds(100);
    o.backoff_max = std::chrono::milliseconds(1000);
    return o;
}

/// Runs r2dscan to its end; a run still going after 30 s is killed and fails the exit check.
r2d::test_support::ProgramResult run_r2dscan(const std::vector<std::string>& args) {
    return r2d::test_support::run_program(R2DSCAN_PATH, args, std::chrono::seconds(30));
}

std::uint64_t u(const nlohmann::json& j, const char* k) { return j.at(k).get<std::uint64_t>(); }

void clean_run(Link link) {
    SimRun run(link, 11);
    LiveDriver d(run.transport(link), e2e_options());
    REQUIRE(d.wait_scans(1000, std::chrono::seconds(90)));
    d.stop();
    const auto st = d.status();
    const auto stats = run.sim->stats();
    const auto scans = d.scans();
    INFO(link_name(link) << ": " << st.last_error);
    CHECK(st.counters.dropped_checksum == 0);
    CHECK(st.counters.dropped_malformed == 0);
    CHECK(st.counters.dropped_truncated == 0);
    CHECK(st.counters.garbage_errors == 0);
    CHECK(st.counters.stuck_stamps == 0);
    CHECK(st.counters.missed_scans == 0);
    CHECK(st.counters.connection_losses == 0);
    CHECK(st.counters.timeouts == 0);
    // Re-estimated every 5 s over 25 s; on a loaded host a burst's round trips can be too slow
    // to trust, and the driver keeps the previous estimate (which the truth checks below judge).
    CHECK(st.counters.clock_bursts + st.counters.clock_bursts_rejected >= 5);
    CHECK(st.counters.clock_bursts >= 1);
    CHECK(u(stats, "scans_corrupted") == 0);

    // Every decoded scan equals the block the simulator says it sent with that stamp.
    const auto truth = r2d::test_support::read_truth_file(run.truth.str());
    std::map<std::uint32_t, const TruthScan*> by_stamp;
    for (const auto& b : truth) {
        CHECK(by_stamp.count(stamp_of(b)) == 0);  // stamps never repeat on one connection
        by_stamp[stamp_of(b)] = &b;
    }
    REQUIRE(scans.size() >= 1000);
    std::size_t matched = 0;
    for (const auto& s : scans) {
        const auto it = by_stamp.find(s.raw_stamp_ms);
        REQUIRE(it != by_stamp.end());
        CHECK(s.ranges_mm == as_u32(it->second->ranges_mm));
        CHECK(s.intensities == as_u32(it->second->intensities));
        ++matched;
    }
    CHECK(matched == scans.size());
    // Every block sent was decoded, except those still in flight when the driver stopped.
    CHECK(truth.size() >= scans.size());
    CHECK(truth.size() <= scans.size() + 20);
    // Host time of step 0 advances by whole scan periods. The tolerance covers the millisecond
    // quantisation, the 50 ppm gain and the offset change at each re-estimation, which grows when
    // a loaded machine delays the TM1 round trips; it is not a timing requirement.
    for (std::size_t k = 1; k < scans.size(); ++k) {
        const auto dt = scans[k].host_step0_ns - scans[k - 1].host_step0_ns;
        const auto periods = std::llround(static_cast<double>(scans[k].stamp_ms - scans[k - 1].stamp_ms) / 25.0);
        CHECK(std::llabs(dt - periods * 25'000'000) <= 5'000'000);
        // The block arrives after its sweep (18.75 ms after step 0), never before step 0.
        CHECK(scans[k].host_receive_ns > scans[k].host_step0_ns);
    }
    std::uint64_t max_gap_ms = 0;
    for (std::size_t k = 1; k < scans.size(); ++k)
        max_gap_ms = std::max<std::uint64_t>(max_gap_ms, scans[k].stamp_ms - scans[k - 1].stamp_ms);
    std::printf("e2e %s clean: %zu scans, clock offset %.6f s, spread %.3f ms, min RTT %.3f ms, drift %s ppm, "
                "bursts %llu, longest stamp gap (clock pause) %llu ms\n",
                link_name(link), scans.size(), static_cast<double>(st.clock_offset_ns) / 1e9,
                static_cast<double>(st.clock_spread_ns) / 1e6, static_cast<double>(st.clock_min_rtt_ns) / 1e6,
                st.drift_ppm ? std::to_string(*st.drift_ppm).c_str() : "n/a",
                static_cast<unsigned long long>(st.counters.clock_bursts),
                static_cast<unsigned long long>(max_gap_ms));
}

void fault_run(Link link) {
    SimRun run(link, 12);
    LiveDriver d(run.transport(link), e2e_options());
    REQUIRE(d.wait_scans(40, std::chrono::seconds(20)));
    auto ctl = [&](const std::string& req) {
        const std::string r = run.sim->control(req);
        INFO(req << " -> " << r);
        REQUIRE(r.rfind("ok", 0) == 0);
    };

    // Phase A, on one connection: 1% corrupted checksums, garbage bursts, hardware-fault status
    // blocks and a short stall (below the stream timeout), for 500 scans.
    ctl("corrupt 0.01");
    for (int i = 0; i < 6; ++i) {
        const auto before = d.status().counters.scans_ok;
        ctl("garbage " + std::to_string(20 + 15 * i));
        if (i == 2) ctl("hwfault 52 200");
        if (i == 4) ctl("stall 300");
        REQUIRE(d.wait_scans(before + 80, std::chrono::seconds(20)));
    }
    // At 1% a few hundred scans could, rarely, carry no corruption at all: keep going (bounded)
    // until a handful were sent, so the exact comparison below always compares something.
    for (int i = 0; i < 200 && u(run.sim->stats(), "scans_corrupted") < 3; ++i)
        std::this_thread::sleep_for(std::chrono::milliseconds(200));
    // Quiesce: no new corruption, then let the blocks already sent arrive.
    ctl("corrupt 0");
    const auto quiet_from = d.status().counters.scans_ok;
    REQUIRE(d.wait_scans(quiet_from + 20, std::chrono::seconds(10)));
    const auto a_stats = run.sim->stats();
    const auto a = d.status();
    const auto a_scans = d.scans();
    {
        INFO(link_name(link) << " phase A: sim " << a_stats.dump());
        CHECK(a.counters.connection_losses == 0);
        CHECK(a.counters.timeouts == 0);
        // Exact: every corrupted block the simulator wrote was dropped for its checksum, and
        // nothing else was dropped.
        CHECK(u(a_stats, "scans_corrupted") >= 1);
        CHECK(a.counters.dropped_checksum == u(a_stats, "scans_corrupted"));
        CHECK(a.counters.dropped_malformed == 0);
        CHECK(a.counters.dropped_truncated == 0);
        // One garbage error per burst.
        CHECK(a.counters.garbage_errors == u(a_stats, "garbage_bursts"));
        CHECK(u(a_stats, "garbage_bursts") == 6);
        // Status blocks: the simulator counts 21-98 together.
        CHECK(a.counters.hw_fault_blocks + a.counters.recovery_blocks + a.counters.other_status_blocks ==
              u(a_stats, "hw_fault_blocks"));
        CHECK(a.counters.hw_fault_blocks >= 1);
        CHECK(a.counters.missed_scans >= u(a_stats, "scans_stalled"));
    }
    // Per block: of everything the simulator wrote in phase A, a block was decoded (with its
    // exact ranges and intensities) if and only if it was not corrupted.
    {
        const auto truth = r2d::test_support::read_truth_file(run.truth.str());
        std::map<std::uint32_t, const ScanRecord*> decoded;
        for (const auto& s : a_scans) decoded[s.raw_stamp_ms] = &s;
        REQUIRE(!a_scans.empty());
        const std::uint32_t first = a_scans.front().raw_stamp_ms;
        const std::uint32_t last = a_scans.back().raw_stamp_ms;
        std::size_t corrupted = 0, delivered = 0;
        for (const auto& b : truth) {
            if (stamp_of(b) < first || stamp_of(b) > last) continue;
            const auto it = decoded.find(stamp_of(b));
            if (b.corrupted) {
                ++corrupted;
                CHECK(it == decoded.end());
            } else {
                ++delivered;
                REQUIRE(it != decoded.end());
                CHECK(it->second->ranges_mm == as_u32(b.ranges_mm));
                CHECK(it->second->intensities == as_u32(b.intensities));
            }
        }
        CHECK(corrupted == a.counters.dropped_checksum);
        CHECK(delivered == a_scans.size());
    }

    // Phase B: a stall longer than the stream timeout, then three unplug/re-plug cycles. Each
    // must end in streaming again.
    std::uint64_t reconnects = a.counters.reconnects;
    auto recovered = [&](std::uint64_t after) {
        return d.wait([&](const utm30lx::Status& s) {
            return s.counters.reconnects > after && s.state == State::streaming;
        }, std::chrono::seconds(30));
    };
    // A frozen timer: repeated stamps are dropped and counted, the stream goes on.
    ctl("freeze 400");
    REQUIRE(d.wait([](const utm30lx::Status& s) { return s.counters.stuck_stamps >= 8; }, std::chrono::seconds(10)));
    REQUIRE(d.wait_scans(d.status().counters.scans_ok + 20, std::chrono::seconds(10)));
    CHECK(d.status().counters.connection_losses == 0);
    ctl("stall 2500");
    REQUIRE(recovered(reconnects));
    reconnects = d.status().counters.reconnects;
    CHECK(d.status().counters.timeouts >= 1);
    for (int cycle = 0; cycle < 3; ++cycle) {
        const auto before = d.status().counters.scans_ok;
        ctl("unplug 700");
        REQUIRE(recovered(reconnects));
        reconnects = d.status().counters.reconnects;
        REQUIRE(d.wait_scans(before + 40, std::chrono::seconds(20)));
    }
    const auto b_stats = run.sim->stats();
    const auto b = d.status();
    // Phase C: dropped bytes (damaged blocks of every kind); only robustness is asserted here,
    // because one lost LF can merge two blocks into one error.
    {
        const auto before = d.status();
        ctl("drop 0.0003");
        REQUIRE(d.wait_scans(before.counters.scans_ok + 80, std::chrono::seconds(30)));
        ctl("drop 0");
        REQUIRE(d.wait_scans(d.status().counters.scans_ok + 40, std::chrono::seconds(30)));
        const auto c = d.status();
        const auto c_stats = run.sim->stats();
        INFO("phase C: sim " << c_stats.dump());
        const auto errors = [](const utm30lx::Counters& k) {
            return k.dropped_checksum + k.dropped_malformed + k.dropped_truncated + k.garbage_errors;
        };
        CHECK(u(c_stats, "scans_damaged_by_drop") >= 1);
        CHECK(errors(c.counters) > errors(before.counters));
        CHECK(c.state == State::streaming);
    }
    d.stop();
    INFO(link_name(link) << " phase B: sim " << b_stats.dump() << " last error: " << b.last_error);
    CHECK(u(b_stats, "unplugs") == 3);
    CHECK(b.counters.reconnects == 4);
    CHECK(b.counters.connection_losses == 4);  // the long stall and three unplugs
    CHECK(b.connection >= 5);
    // Nothing was corrupted after phase A, so the checksum count did not move.
    CHECK(b.counters.dropped_checksum == a.counters.dropped_checksum);
    CHECK(b.counters.dropped_malformed == 0);
    CHECK(run.sim->running());
    std::printf("e2e %s faults: %llu scans, %llu checksum drops (= sim), %llu garbage, %llu hw/98 blocks, "
                "%llu stuck stamps, %llu timeouts, %llu losses, %llu reconnects, %llu open failures, %llu handshake failures\n",
                link_name(link), static_cast<unsigned long long>(b.counters.scans_ok),
                static_cast<unsigned long long>(b.counters.dropped_checksum),
                static_cast<unsigned long long>(b.counters.garbage_errors),
                static_cast<unsigned long long>(b.counters.hw_fault_blocks + b.counters.recovery_blocks),
                static_cast<unsigned long long>(b.counters.stuck_stamps),
                static_cast<unsigned long long>(b.counters.timeouts),
                static_cast<unsigned long long>(b.counters.connection_losses),
                static_cast<unsigned long long>(b.counters.reconnects),
                static_cast<unsigned long long>(b.counters.open_failures),
                static_cast<unsigned long long>(b.counters.handshake_failures));
}

void record_replay(Link link) {
    SimRun run(link, 13);
    TempPath log("r2d-e2e-rec");
    auto opts = e2e_options();
    opts.clock_period = std::chrono::milliseconds(2000);  // the recording includes re-estimations
    std::vector<ScanRecord> live;
    utm30lx::Counters live_counters;
    {
        LiveDriver d(run.transport(link, log.str()), opts);
        REQUIRE(d.wait_scans(40, std::chrono::seconds(20)));
        REQUIRE(run.sim->control("corrupt 0.03") == "ok");
        REQUIRE(run.sim->control("garbage 25") == "ok");
        REQUIRE(d.wait_scans(240, std::chrono::seconds(30)));
        d.stop();
        live = d.scans();
        live_counters = d.status().counters;
    }
    auto ropts = opts;
    ropts.reconnect = false;
    r2d::test::DriverHarness h([&](asio::io_context& io) {
        return std::make_unique<transport::ReplayTransport>(io, log.str(), transport::ReplayPacing::fast);
    }, ropts);
    REQUIRE(h.run(std::chrono::seconds(60)));
    INFO(link_name(link));
    REQUIRE(live.size() >= 240);
    CHECK(h.scans.size() == live.size());
    CHECK(h.scans == live);  // stamps, host times, ranges, intensities: bit for bit
    const auto rc = h.status().counters;
    CHECK(rc.dropped_checksum == live_counters.dropped_checksum);
    CHECK(rc.garbage_errors == live_counters.garbage_errors);
    CHECK(rc.clock_bursts == live_counters.clock_bursts);
    CHECK(h.transport<transport::ReplayTransport>().stats().write_mismatches == 0);
    std::printf("e2e %s record/replay: %zu scans identical, %llu checksum drops, %llu clock bursts\n",
                link_name(link), live.size(), static_cast<unsigned long long>(rc.dropped_checksum),
                static_cast<unsigned long long>(rc.clock_bursts));
}

/// One plausible unit of the driver matrix: how it answers and how it counts clusters.
struct UnitVariant {
    const char* name;
    bool scan_grid;      ///< replies on the 25 ms scan grid; else at once (no latency at all)
    bool cluster_floor;  ///< floor(steps/cluster) values per scan; else ceil
    Link link;
};

/// The shipped room configuration with the variant's keys changed.
std::string variant_config(const UnitVariant& v) {
    std::ifstream in(R2D_SOURCE_DIR "/config/sim/utm30lx-room.toml");
    std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    auto set = [&](const std::string& from, const std::string& to) {
        const auto at = text.find(from);
        REQUIRE(at != std::string::npos);
        text.replace(at, from.size(), to);
    };
    if (v.scan_grid) {
        set("reply_timing = \"immediate\"", "reply_timing = \"scan_grid\"");
    } else {
        set("reply_delay_ms = 0.5", "reply_delay_ms = 0.0");
        set("reply_jitter_ms = 0.4", "reply_jitter_ms = 0.0");
    }
    if (v.cluster_floor) set("cluster_rule = \"ceil\"", "cluster_rule = \"floor\"");
    return text;
}

/// A short stream from one unit variant: streaming reached, every scan equal to the
/// simulator's truth (values counted by the unit's rule), step 0 placed on the host clock.
void variant_run(const UnitVariant& v) {
    TempPath config("r2d-e2e-unit");
    {
        std::ofstream out(config.str());
        out << variant_config(v);
    }
    SimRun run(v.link, 21, config.str());
    auto opts = e2e_options();
    opts.cluster = 3;  // 1081 steps: 361 values by ceil, 360 by floor
    opts.clock_period = std::chrono::milliseconds(60'000);
    LiveDriver d(run.transport(v.link), opts);
    const bool streamed = d.wait_scans(40, std::chrono::seconds(10));  // ~1 s of scans
    d.stop();
    const auto st = d.status();
    const auto scans = d.scans();
    INFO(v.name << ": state " << utm30lx::to_string(st.state) << ", last error: " << st.last_error << ", "
                << st.counters.scans_ok << " scans, dropped checksum/malformed/truncated "
                << st.counters.dropped_checksum << "/" << st.counters.dropped_malformed << "/"
                << st.counters.dropped_truncated << ", timeouts " << st.counters.timeouts);
    REQUIRE(streamed);
    CHECK(st.counters.dropped_checksum + st.counters.dropped_malformed + st.counters.dropped_truncated == 0);
    CHECK(st.counters.garbage_errors == 0);
    CHECK(st.counters.timeouts == 0);
    CHECK(st.counters.connection_losses == 0);

    const auto truth = r2d::test_support::read_truth_file(run.truth.str());
    std::map<std::uint32_t, const TruthScan*> by_stamp;
    for (const auto& b : truth) by_stamp[stamp_of(b)] = &b;
    // The simulator's clock starts at its own epoch: the smallest receive delay over the scans
    // places it on the host clock (to within the shortest transport delay).
    std::int64_t epoch_ns = std::numeric_limits<std::int64_t>::max();
    for (const auto& s : scans) {
        const auto it = by_stamp.find(s.raw_stamp_ms);
        REQUIRE(it != by_stamp.end());
        epoch_ns = std::min(epoch_ns, s.host_receive_ns - it->second->emit_ns);
    }
    std::vector<std::int64_t> step0_errors_ns;
    for (const auto& s : scans) {
        const TruthScan& b = *by_stamp.at(s.raw_stamp_ms);
        CHECK(s.ranges_mm.size() == (v.cluster_floor ? 360u : 361u));
        CHECK(s.ranges_mm == as_u32(b.ranges_mm));
        CHECK(s.intensities == as_u32(b.intensities));
        step0_errors_ns.push_back(s.host_step0_ns - (epoch_ns + b.step0_ns));
    }
    std::sort(step0_errors_ns.begin(), step0_errors_ns.end());
    const std::int64_t median_error_ns = step0_errors_ns[step0_errors_ns.size() / 2];
    std::printf("e2e matrix %s: %zu scans, step 0 on the host clock off by %+.3f ms (median), clock min RTT %.3f ms\n",
                v.name, scans.size(), static_cast<double>(median_error_ns) / 1e6,
                static_cast<double>(st.clock_min_rtt_ns) / 1e6);
    // The stamp is whole milliseconds and the epoch estimate carries a transport delay, so a
    // few milliseconds are allowed; half a 25 ms round trip is not. The clock's offset is known
    // to within half its shortest round trip, which a loaded host lengthens: that much more.
    const std::int64_t allowed_ns = std::max<std::int64_t>(3'000'000, st.clock_min_rtt_ns / 2 + 1'000'000);
    REQUIRE(allowed_ns < 12'500'000);
    CHECK(std::llabs(median_error_ns) <= allowed_ns);
}

}  // namespace

TEST_CASE("e2e matrix: the driver streams from every plausible UTM-30LX", "[driver][e2e][matrix]") {
    const UnitVariant v = GENERATE(values<UnitVariant>({
        {"no latency, ceil, pty", false, false, Link::pty},
        {"no latency, ceil, tcp", false, false, Link::tcp},
        {"no latency, floor, pty", false, true, Link::pty},
        {"no latency, floor, tcp", false, true, Link::tcp},
        {"25 ms grid, ceil, pty", true, false, Link::pty},
        {"25 ms grid, ceil, tcp", true, false, Link::tcp},
        {"25 ms grid, floor, pty", true, true, Link::pty},
        {"25 ms grid, floor, tcp", true, true, Link::tcp},
    }));
    variant_run(v);
}

TEST_CASE("e2e tcp: a driver that did not run for a while is no timeout", "[driver][e2e][tcp][pause]") {
    // While the process does not run (SIGSTOP, a loaded machine) the sensor goes on sending;
    // when it runs again its watchdog tick may come before the read of the bytes waiting. The
    // time not run must not count as the sensor's silence, or a healthy stream is dropped and
    // the blocks in the socket are lost uncounted.
    SimRun run(Link::tcp, 21);
    utm30lx::DriverOptions o = e2e_options();
    o.stream_timeout = std::chrono::milliseconds(250);  // the daemon's
    LiveDriver d(run.transport(Link::tcp), o);
    REQUIRE(d.wait_scans(40, std::chrono::seconds(20)));
    for (int i = 0; i < 8; ++i) {
        const auto before = d.status().counters.scans_ok;
        d.pause(std::chrono::milliseconds(600));
        REQUIRE(d.wait_scans(before + 30, std::chrono::seconds(10)));
    }
    const utm30lx::Status st = d.status();
    INFO("last error: " << st.last_error);
    CHECK(st.counters.timeouts == 0);
    CHECK(st.counters.connection_losses == 0);
    CHECK(st.counters.reconnects == 0);
}

TEST_CASE("e2e pty: 1000 clean scans equal the simulator's truth", "[driver][e2e][pty]") { clean_run(Link::pty); }
TEST_CASE("e2e tcp: 1000 clean scans equal the simulator's truth", "[driver][e2e][tcp]") { clean_run(Link::tcp); }
TEST_CASE("e2e pty: faults are survived and counted exactly", "[driver][e2e][pty][faults]") { fault_run(Link::pty); }
TEST_CASE("e2e tcp: faults are survived and counted exactly", "[driver][e2e][tcp][faults]") { fault_run(Link::tcp); }
TEST_CASE("e2e pty: record then replay reproduces the decoded scans", "[driver][e2e][pty][replay]") { record_replay(Link::pty); }
TEST_CASE("e2e tcp: record then replay reproduces the decoded scans", "[driver][e2e][tcp][replay]") { record_replay(Link::tcp); }

TEST_CASE("e2e r2dscan streams the simulator and exits 0 after --seconds", "[driver][e2e][tool]") {
    SimRun run(Link::tcp, 14);
    const auto scan = run_r2dscan({"--tcp", "127.0.0.1:" + std::to_string(run.sim->ready().tcp_port), "--seconds", "2",
                                   "--intensity", "--log-level", "warn"});
    const std::string out = scan.stdout_text + scan.stderr_text;
    INFO(out);
    CHECK(scan.status == ExitStatus::exited(0));
    CHECK(out.find("t=1s streaming rate=") != std::string::npos);
    CHECK(out.find("t=2s streaming") != std::string::npos);
    CHECK(out.find("r540=") != std::string::npos);
    CHECK(out.find("summary: done after 2 s") != std::string::npos);
    // The clock's line: the handshake's burst accepted, none rejected on a quiet 2 s run.
    CHECK(out.find(" clock_bursts=1 clock_rejected=0 ") != std::string::npos);
}

TEST_CASE("e2e r2dscan fails clearly when the device does not exist", "[driver][e2e][tool]") {
    const auto scan = run_r2dscan({"--device", "/dev/nonexistent-r2d", "--seconds", "5", "--connect-timeout", "1",
                                   "--log-level", "off"});
    const std::string out = scan.stdout_text + scan.stderr_text;
    INFO(out);
    CHECK(scan.status == ExitStatus::exited(1));
    CHECK(out.find("r2dscan: no scan stream within 1 s") != std::string::npos);
    CHECK(out.find("/dev/nonexistent-r2d: open: No such file or directory") != std::string::npos);
}

namespace {

struct Step0Error {
    double since_first_s = 0.0;  ///< true step 0, s after the first scan's
    double error_ms = 0.0;       ///< host step 0 minus true step 0
    bool settled = false;
};

/// Runs the driver against r2dsim's rig (config `config_path`) for `scans` scans and returns each
/// scan's step 0 on the host clock against the truth. The rig's r2dsim writes its PTU truth too:
/// each line's host_ns - sim_ns is the simulator's epoch on CLOCK_MONOTONIC exactly, so each
/// block's true step 0 is known on the host clock.
std::vector<Step0Error> step0_errors(const std::string& config_path, std::size_t scans) {
    TempPath scan_truth("r2d-e2e-scan-truth"), ptu_truth("r2d-e2e-ptu-truth");
    SimProcess sim(R2DSIM_PATH, {"--config", config_path, "--tcp", "127.0.0.1:0", "--ptu-tcp", "127.0.0.1:0",
                                 "--scan-truth", scan_truth.str(), "--ptu-truth", ptu_truth.str(), "--log-level", "warn"});
    const std::string port = std::to_string(sim.ready().tcp_port);
    auto options = e2e_options();
    options.clock_period = std::chrono::milliseconds(60'000);  // the daemon's: 2 s at first, then longer
    LiveDriver d([&](asio::io_context& io) { return std::make_unique<transport::TcpTransport>(io, "127.0.0.1", port); },
                 options);
    REQUIRE(d.wait_scans(scans, std::chrono::seconds(static_cast<long>(scans / 40 + 30))));
    d.stop();
    sim.stop();
    std::int64_t epoch_ns = 0;
    {
        std::ifstream in(ptu_truth.str());
        std::string line;
        REQUIRE(std::getline(in, line));
        const auto j = nlohmann::json::parse(line);
        epoch_ns = j.at("host_ns").get<std::int64_t>() - j.at("sim_ns").get<std::int64_t>();
    }
    std::map<std::uint32_t, const TruthScan*> by_stamp;
    const auto truth = r2d::test_support::read_truth_file(scan_truth.str());
    for (const auto& b : truth) by_stamp[stamp_of(b)] = &b;
    std::vector<Step0Error> out;
    std::int64_t first_ns = 0;
    for (const auto& s : d.scans()) {
        const auto it = by_stamp.find(s.raw_stamp_ms);
        if (it == by_stamp.end()) continue;
        const std::int64_t truth_ns = epoch_ns + it->second->step0_ns;
        if (out.empty()) first_ns = truth_ns;
        out.push_back({static_cast<double>(truth_ns - first_ns) * 1e-9,
                       static_cast<double>(s.host_step0_ns - truth_ns) * 1e-6, s.timing_settled});
    }
    REQUIRE(out.size() >= scans * 3 / 4);
    return out;
}

struct Spread {
    double p05_ms = 0.0, median_ms = 0.0, p95_ms = 0.0;
};
Spread spread_of(std::vector<double> v) {
    REQUIRE(!v.empty());
    std::sort(v.begin(), v.end());
    return {v[v.size() / 20], v[v.size() / 2], v[v.size() * 19 / 20]};
}

}  // namespace

TEST_CASE("e2e rig: step 0 on the host clock against r2dsim's own clock, the motor on true time", "[driver][e2e][timing]") {
    // r2dsim's default: the scans are periodic in true time and the timer gains 50 ppm, so the
    // scans' phase slides through the timer's millisecond and the whole-millisecond stamps step
    // by 26 ms every 20 s. A scan's time mapped stamp by stamp would carry that sawtooth; through
    // the stamps' line it is exact once the phase has crossed two boundaries (at about 40 s
    // here: the first pins the scans next to it, the second the line's slope).
    const auto errors = step0_errors(R2D_SOURCE_DIR "/config/sim/rig.toml", 2000);
    // Settled for good from the second crossing; the first settles the scans right after it
    // for a moment.
    std::vector<double> settled, unsettled;
    double first_settled_s = -1.0;
    for (const auto& e : errors) {
        (e.settled ? settled : unsettled).push_back(e.error_ms);
        if (!e.settled) first_settled_s = -1.0;
        else if (first_settled_s < 0) first_settled_s = e.since_first_s;
    }
    REQUIRE(first_settled_s >= 0);
    REQUIRE(!settled.empty());
    const Spread a = spread_of(settled), b = spread_of(unsettled);
    std::printf("e2e rig (motor on true time): settled after %.1f s; before: median %+.3f ms, 5%% %+.3f, 95%% %+.3f; "
                "after (%zu scans): median %+.3f ms, 5%% %+.3f, 95%% %+.3f\n",
                first_settled_s, b.median_ms, b.p05_ms, b.p95_ms, settled.size(), a.median_ms, a.p05_ms, a.p95_ms);
    CHECK(first_settled_s <= 45.0);
    // Settled: a constant (the round trips' asymmetry) and a wander well under the tenth of a
    // millisecond that a timing-offset calibration needs. A stamp taken to mark the rear
    // (3.1 ms), or a lost correction of the transfer, is far outside.
    CHECK(std::abs(a.median_ms) <= 0.4);
    CHECK(a.p95_ms - a.p05_ms <= 0.1);
    // Before: the stamp's millisecond, not more.
    CHECK(b.p05_ms >= -1.2);
    CHECK(b.p95_ms <= 1.2);
}

TEST_CASE("e2e rig: step 0 against r2dsim's own clock, the motor on the timer's crystal", "[driver][e2e][timing]") {
    // Stamps exactly 25 ms apart for ever: where in its millisecond step 0 falls is not in them,
    // so the scans never settle; their times are off by a constant within the millisecond.
    TempPath config("r2d-e2e-rig-timer");
    {
        std::ifstream in(R2D_SOURCE_DIR "/config/sim/rig.toml");
        std::stringstream text;
        text << in.rdbuf();
        std::string toml = text.str();
        const std::string section = "[timing]\n";
        const auto at = toml.find(section);
        REQUIRE(at != std::string::npos);
        toml.insert(at + section.size(), "scan_clock = \"timer\"\nscan_timer_phase_ms = 0.8\n");
        std::ofstream(config.str()) << toml;
    }
    const auto errors = step0_errors(config.str(), 480);
    std::vector<double> after_5s;
    for (const auto& e : errors) {
        CHECK_FALSE(e.settled);
        if (e.since_first_s >= 5.0) after_5s.push_back(e.error_ms);  // the drift known by then
    }
    const Spread a = spread_of(after_5s);
    std::printf("e2e rig (motor on the timer): never settled; after 5 s: median %+.3f ms, 5%% %+.3f, 95%% %+.3f\n",
                a.median_ms, a.p05_ms, a.p95_ms);
    CHECK(std::abs(a.median_ms) <= 1.0);
    CHECK(a.p95_ms - a.p05_ms <= 0.15);
}
