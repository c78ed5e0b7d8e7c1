// End to end: the PTU driver against the real simulator program (r2dsim's PTU-D48E), over TCP
// and over its pty: handshake from the factory defaults, continuous pan with phi(t) checked
// against the truth file, a tilt move to a target and back with await while pan spins, and
// faults (lost replies, an unplug, a limit event) recovered. Each run stays under ~20 s.
#include "support/ptu_live.hpp"
#include "support/sim_process.hpp"

#include "r2d/common/log.hpp"
#include "r2d/common/text.hpp"
#include "r2d/common/units.hpp"
#include "r2d/ptu_d48e/driver.hpp"
#include "r2d/transport/serial.hpp"
#include "r2d/transport/tcp.hpp"

#include <boost/asio/executor_work_guard.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/post.hpp>
#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>

#include <atomic>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <future>
#include <stdexcept>
#include <thread>
#include <unistd.h>

using namespace r2d;
using namespace r2d::ptu_d48e;
using r2d::test_support::SimProcess;
using namespace std::chrono_literals;
namespace asio = boost::asio;

namespace {
using r2d::units::kPi;
using r2d::test_support::e2e_options;
using r2d::test_support::Live;
using r2d::test_support::rate_tolerance_rad_per_s;
using r2d::test_support::read_truth;
using r2d::test_support::temp_path;
using r2d::test_support::truth_at;

/// r2dsim with its PTU on TCP and a control socket, for the fault tests.
struct FaultySim {
    SimProcess sim{R2DSIM_PATH, {"--no-tcp", "--pty", temp_path("utm-pty"), "--ptu-tcp", "127.0.0.1:0", "--control",
                                 temp_path("ctl"), "--log-level", "warn"}};
    std::string host, port;
    FaultySim() {
        const auto hp = text::parse_host_port(sim.ready().field("ptu_tcp"));
        if (!hp) throw std::runtime_error("r2dsim gave no PTU TCP endpoint");
        host = hp->host;
        port = std::to_string(hp->port);
    }
    [[nodiscard]] Live::Maker tcp() const {
        return [h = host, p = port](asio::io_context& io) { return std::make_unique<transport::TcpTransport>(io, h, p); };
    }
    std::string control(const std::string& request) { return sim.control(request); }
};
}  // namespace

namespace {
/// tau(t) against r2dsim's truth during a tilt move: within its sigma (four of them, and a count
/// for the truth file's own interpolation), and it saw the tilt move.
void check_tilt_model(const std::vector<std::pair<std::int64_t, TiltEstimate>>& tilts,
                      const std::vector<r2d::test_support::TruthLine>& truth) {
    REQUIRE(tilts.size() > 50);
    const double count_rad = units::arcsec_to_rad(11.571429);
    std::size_t moving = 0, outside = 0;
    double worst_sigmas = 0.0;
    for (const auto& [t, e] : tilts) {
        if (!e.still) ++moving;
        const double err = std::abs(e.angle_rad - r2d::test_support::truth_tilt_at(truth, t));
        const double sigmas = err / (e.sigma_rad + count_rad);
        worst_sigmas = std::max(worst_sigmas, sigmas);
        if (sigmas > 4.0) ++outside;
    }
    INFO(tilts.size() << " instants, " << moving << " moving, worst " << worst_sigmas << " sigma");
    CHECK(moving > 20);
    CHECK(outside == 0);
}
}  // namespace

TEST_CASE("e2e: configure, pan continuously, tilt to a target and back, over TCP and pty", "[ptu_driver][e2e]") {
    const bool use_pty = GENERATE(false, true);
    INFO((use_pty ? "pty" : "tcp"));
    const std::string truth_path = temp_path("ptu-truth");
    const std::string link = temp_path("ptu-pty");
    std::vector<std::string> args{"--no-tcp", "--pty", temp_path("utm-pty"), "--ptu-truth", truth_path, "--log-level", "warn"};
    if (use_pty) {
        args.push_back("--ptu-pty");
        args.push_back(link);
    } else {
        args.push_back("--ptu-tcp");
        args.push_back("127.0.0.1:0");
    }
    SimProcess sim(R2DSIM_PATH, args);
    const std::string endpoint = sim.ready().field(use_pty ? "ptu_pty" : "ptu_tcp");
    REQUIRE_FALSE(endpoint.empty());
    DriverOptions o = e2e_options();
    o.pan_acceleration = 4000;
    o.tilt_speed = 4000;
    Live live(
        [&](asio::io_context& io) -> std::unique_ptr<transport::Transport> {
            if (use_pty) return std::make_unique<transport::SerialTransport>(io, endpoint, transport::SerialOptions{9600, true});
            const auto hp = text::parse_host_port(endpoint);
            REQUIRE(hp);
            return std::make_unique<transport::TcpTransport>(io, hp->host, std::to_string(hp->port));
        },
        o);
    REQUIRE(live.wait([](const Status& s) { return s.state == State::ready; }, 10s));
    const Status s0 = live.status();
    CHECK(s0.unit.pan_resolution_arcsec == Approx(23.142857));
    CHECK(s0.unit.tilt_max > s0.unit.tilt_min);

    const auto spin = live.run([](PtuDriver& d, PtuDriver::Completion c) { d.pan_continuous(20.0, c); });
    REQUIRE(spin.ok());
    std::this_thread::sleep_for(2500ms);  // past the ramp
    // Tilt to a target and back while pan spins (await by polling), tau(t) sampled 30 ms in the
    // past meanwhile.
    std::vector<std::pair<std::int64_t, TiltEstimate>> tilts;
    auto moving = std::async(std::launch::async, [&] {
        return live.run([](PtuDriver& d, PtuDriver::Completion c) { d.move_to_deg(Axis::tilt, -20.0, true, c); });
    });
    while (moving.wait_for(5ms) != std::future_status::ready) {
        const std::int64_t t = transport::monotonic_now_ns() - 30'000'000;
        if (auto e = live.tilt_at(t)) tilts.emplace_back(t, *e);
    }
    const auto there = moving.get();
    INFO(there.describe());
    CHECK(there.ok());
    CHECK(live.status().positions.tilt_counts == there.value);
    const auto back = live.run([](PtuDriver& d, PtuDriver::Completion c) { d.move_to(Axis::tilt, 0, true, c); });
    CHECK(back.ok());
    CHECK(live.status().positions.tilt_counts == 0);

    // phi(t) over one second, 100 ms in the past.
    std::vector<std::pair<std::int64_t, PanEstimate>> evals;
    const std::int64_t start = transport::monotonic_now_ns();
    while (transport::monotonic_now_ns() < start + 1'200'000'000) {
        const std::int64_t t = transport::monotonic_now_ns() - 100'000'000;
        if (auto e = live.pan_at(t)) evals.emplace_back(t, *e);
        std::this_thread::sleep_for(5ms);
    }
    const auto halted = live.run([](PtuDriver& d, PtuDriver::Completion c) { d.halt(c); });
    CHECK(halted.ok());
    const Status s1 = live.status();
    CHECK(s1.counters.device_errors == 0);
    CHECK(s1.counters.timeouts == 0);
    sim.stop();
    const auto truth = read_truth(truth_path);
    std::filesystem::remove(truth_path);
    check_tilt_model(tilts, truth);
    REQUIRE(evals.size() > 50);
    double sum_sq = 0;
    double rate_sum = 0;
    for (const auto& [t, e] : evals) {
        const double err = wrap_pi(e.angle_rad - truth_at(truth, t));
        sum_sq += err * err;
        rate_sum += e.rate_rad_per_s;
        INFO("rate " << e.rate_rad_per_s * 180 / kPi << " +- " << e.rate_sigma_rad_per_s * 180 / kPi << " deg/s");
        CHECK(std::abs(e.rate_rad_per_s - 20.0 * kPi / 180) <= rate_tolerance_rad_per_s(e, 20.0 * kPi / 180));
    }
    // Averaged over the second, the jitter cancels.
    CHECK(rate_sum / static_cast<double>(evals.size()) * 180 / kPi == Approx(20.0).epsilon(0.01));
    const double rms_deg = std::sqrt(sum_sq / static_cast<double>(evals.size())) * 180 / kPi;
    INFO("phi(t) RMS error " << rms_deg << " deg over " << evals.size() << " instants");
    CHECK(rms_deg < 0.05);  // generous on a loaded machine; the benchmark prints the real figure
}

TEST_CASE("e2e: lost replies, an unplug, garbage, a stall and a limit event are recovered and counted", "[ptu_driver][e2e]") {
    log::Capture capture;
    FaultySim sim;
    DriverOptions o = e2e_options();
    o.poll_period = 20ms;
    Live live(sim.tcp(), o);
    REQUIRE(live.wait([](const Status& s) { return s.state == State::ready; }, 10s));
    REQUIRE(live.wait([](const Status& s) { return s.counters.polls >= 10; }, 5s));

    // 20% lost replies for a second: retries, perhaps reconnects, and polling goes on.
    REQUIRE(sim.control("ptu lost_reply 0.2").rfind("ok", 0) == 0);
    std::this_thread::sleep_for(1500ms);
    REQUIRE(sim.control("ptu clear").rfind("ok", 0) == 0);
    const auto polls = live.status().counters.polls;
    REQUIRE(live.wait([&](const Status& s) { return s.state == State::ready && s.counters.polls >= polls + 10; }, 10s));
    CHECK(live.status().counters.timeouts >= 1);
    CHECK(live.status().counters.retries >= 1);

    // Unplug for 500 ms: the connection drops, the driver reconnects.
    const auto reconnects = live.status().counters.reconnects;
    REQUIRE(sim.control("ptu unplug 500").rfind("ok", 0) == 0);
    REQUIRE(live.wait([&](const Status& s) { return s.counters.reconnects > reconnects && s.state == State::ready; }, 15s));

    // A garbage burst: counted as undecodable or unsolicited, the stream resynchronises at the
    // next line end, and polling goes on without a reconnect.
    {
        const Status before = live.status();
        REQUIRE(sim.control("ptu garbage 64").rfind("ok", 0) == 0);
        REQUIRE(live.wait([&](const Status& s) {
            return s.counters.decode_errors + s.counters.unsolicited_lines > before.counters.decode_errors + before.counters.unsolicited_lines &&
                   s.counters.polls >= before.counters.polls + 20;
        }, 10s));
        CHECK(live.status().state == State::ready);
    }

    // A 1.5 s stall (commands ignored): the command in flight times out, is retried or the link
    // reconnected, and polling resumes; every timeout is counted.
    {
        const Status before = live.status();
        REQUIRE(sim.control("ptu stall 1500").rfind("ok", 0) == 0);
        REQUIRE(live.wait([&](const Status& s) {
            return s.counters.timeouts > before.counters.timeouts && s.state == State::ready &&
                   s.counters.polls >= before.counters.polls + 20;
        }, 15s));
    }

    // A spurious limit event.
    REQUIRE(sim.control("ptu limit_event P").rfind("ok", 0) == 0);
    // The driver counts the event in its status, then calls the limit sink on its io thread:
    // wait for both, then check that it was one event.
    REQUIRE(live.wait([&](const Status& s) { return s.counters.pan_limit_events >= 1 && live.limit_events >= 1; }, 5s));
    CHECK(live.status().counters.pan_limit_events == 1);
    CHECK(live.limit_events == 1);
    const auto cmd = live.run([](PtuDriver& d, PtuDriver::Completion c) { d.move_to(Axis::tilt, 1000, true, c); });
    CHECK(cmd.ok());
}

TEST_CASE("e2e: replies r2dsim sends late are their own commands' answers: a value query, a move, a poll", "[ptu_driver][e2e][resync]") {
    // r2dsim's late_reply fault holds the next replies back (and, since the unit answers in
    // order, every reply behind them): the command times out, and its reply comes later.
    log::Capture capture;
    FaultySim sim;
    const Live::Maker tcp = sim.tcp();
    DriverOptions o = e2e_options();
    o.query_timeout = 300ms;
    o.poll_timeout = 300ms;
    {
        // Commands only: the two late replies are the command's and the marker's.
        DriverOptions quiet = o;
        quiet.poll = false;
        Live live(tcp, quiet);
        REQUIRE(live.wait([](const Status& s) { return s.state == State::ready; }, 10s));
        REQUIRE(sim.control("ptu late_reply 2 400").rfind("ok", 0) == 0);
        const auto px = live.run([](PtuDriver& d, PtuDriver::Completion c) { d.raw("PX", 300ms, c); });
        const auto tx = live.run([](PtuDriver& d, PtuDriver::Completion c) { d.raw("TX", 300ms, c); });
        CHECK(px.ok());
        CHECK(px.value == live.status().unit.pan_max);
        CHECK(tx.value == live.status().unit.tilt_max);
        REQUIRE(sim.control("ptu late_reply 2 400").rfind("ok", 0) == 0);
        const auto move = live.run([](PtuDriver& d, PtuDriver::Completion c) { d.move_to(Axis::tilt, -500, false, c); });
        const auto tp = live.run([](PtuDriver& d, PtuDriver::Completion c) { d.raw("TN", 300ms, c); });
        CHECK(move.ok());
        CHECK(tp.value == live.status().unit.tilt_min);
        const Status s = live.status();
        CHECK(s.counters.timeouts == 2);
        CHECK(s.counters.resyncs == 2);
        CHECK(s.counters.late_replies == 2);
        CHECK(s.counters.retries == 0);
        CHECK(s.counters.decode_errors == 0);
        CHECK(s.counters.connection_losses == 0);
    }
    {
        // Polling back to back: a late poll is a reading, never a sample of phi(t).
        Live live(tcp, o);
        REQUIRE(live.wait([](const Status& s) { return s.state == State::ready && s.counters.polls >= 20; }, 10s));
        const Status before = live.status();
        REQUIRE(sim.control("ptu late_reply 1 400").rfind("ok", 0) == 0);
        REQUIRE(live.wait([&](const Status& s) { return s.counters.resyncs == 1 && s.counters.polls >= before.counters.polls + 20; }, 10s));
        const Status s = live.status();
        CHECK(s.counters.late_replies == 1);
        CHECK(s.counters.samples_rejected >= before.counters.samples_rejected + 1);
        CHECK(s.counters.connection_losses == 0);
        CHECK(s.counters.decode_errors == 0);
    }
}

TEST_CASE("e2e rig: phi(t) on the host clock against r2dsim's truth at the daemon's poll period", "[ptu_driver][e2e][timing]") {
    // The pan model is the PTU half of the LIDAR-to-PTU timing the calibration estimates: it must
    // not add an offset of its own, at either of the calibration's speeds.
    const std::string truth_path = temp_path("ptu-truth");
    SimProcess sim(R2DSIM_PATH, {"--config", R2D_SOURCE_DIR "/config/sim/rig.toml", "--tcp", "127.0.0.1:0", "--ptu-tcp",
                                 "127.0.0.1:0", "--ptu-truth", truth_path, "--log-level", "warn"});
    const auto hp = text::parse_host_port(sim.ready().field("ptu_tcp"));
    REQUIRE(hp);
    DriverOptions o = e2e_options();
    o.poll_period = 20ms;  // the daemon's
    o.pan_acceleration = 20000;
    Live live([&](asio::io_context& io) { return std::make_unique<transport::TcpTransport>(io, hp->host, std::to_string(hp->port)); }, o);
    REQUIRE(live.wait([](const Status& s) { return s.state == State::ready; }, 10s));
    struct Eval {
        double speed;
        std::int64_t lag_ns;
        std::int64_t t;
        PanEstimate e;
    };
    std::vector<Eval> evals;
    for (const double speed : {20.0, 60.0}) {
        REQUIRE(live.run([speed](PtuDriver& d, PtuDriver::Completion c) { d.pan_continuous(speed, c); }).ok());
        std::this_thread::sleep_for(1500ms);
        const std::int64_t start = transport::monotonic_now_ns();
        while (transport::monotonic_now_ns() < start + 2'000'000'000) {
            for (const std::int64_t lag : {10'000'000LL, 40'000'000LL}) {
                const std::int64_t t = transport::monotonic_now_ns() - lag;
                if (auto e = live.pan_at(t)) evals.push_back({speed, lag, t, *e});
            }
            std::this_thread::sleep_for(7ms);
        }
    }
    sim.stop();
    const auto truth = read_truth(truth_path);
    std::filesystem::remove(truth_path);
    for (const double speed : {20.0, 60.0})
        for (const std::int64_t lag : {10'000'000LL, 40'000'000LL}) {
            double sum_ms = 0;
            std::size_t n = 0;
            for (const Eval& v : evals) {
                if (v.speed != speed || v.lag_ns != lag) continue;
                const double err = wrap_pi(v.e.angle_rad - truth_at(truth, v.t));
                sum_ms += err / v.e.rate_rad_per_s * 1e3;
                ++n;
            }
            REQUIRE(n > 50);
            const double bias_ms = sum_ms / static_cast<double>(n);
            std::printf("e2e rig: pan %g deg/s, asked %lld ms back: phi(t) ahead of the truth by %+.3f ms (mean of %zu)\n",
                        speed, static_cast<long long>(lag / 1'000'000), bias_ms, n);
            // The polls' stamps are midpoints of their round trips, wire times removed: what is
            // left is the host's scheduling, symmetric on average. A tenth of a millisecond is
            // the calibration's timing target.
            CHECK(std::abs(bias_ms) <= 0.1);
        }
}
