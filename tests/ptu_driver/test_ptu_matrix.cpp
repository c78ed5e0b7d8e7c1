// The PTU-D48E driver against every plausible unit: the real r2dsim program, started per variant
// with a small [ptu] table written to a temporary TOML file, over TCP or its pty. Each variant
// must reach ready with everything read from the unit, then behave: a short continuous pan whose
// phi(t) matches the --ptu-truth file within the e2e test's tolerances, a tilt goto and back with
// await while pan spins, and the status it reports (unit values, counters, the banner or power-up
// lines it saw).
//
// What varies, and why these combinations rather than the full product (which would take many
// minutes of real time for little more coverage):
// - The handshake's first replies are where the unit's modes matter: echo on or off at connect
//   and verbose or terse factory feedback, three of the four combinations on each link (each link
//   has its own factory modes). Later replies are terse and echo-free in every variant.
// - Reply shape matters to the reader and to the poll stamps: TCP replies whole (the default) or
//   paced byte by byte, the pty always paced at 9600 or at 2400 baud. The slow rate is crossed
//   with echo on and verbose (the longest replies, under the query timeout) and with power-up
//   text (the longest wait before ED's reply).
// - Text at connect: the TCP banner on every connect, only on the first (a second driver must
//   not wait for it nor miss its first reply), or never; the pty's power-up text absent, during
//   the banner drain, during the handshake (with ED's reply queued behind it), or so late that
//   ED times out first; unsolicited lines among it; random garbage during the drain and during
//   the handshake.
// - Latency 0, and a few ms with jitter, on each link (the stamps must not assume instant replies).
// - PD's two readings: the driver pans with PS in velocity mode and never sends PD, so one
//   variant per link with pd_adds_to = "current" checks that it does not depend on it.
// Each variant takes 2.5 to 4.5 s of real time (the 2400 baud ones longest: their handshake and
// a fit window of polls take four times as long); the matrix about 45 s.
#include "support/ptu_live.hpp"
#include "support/sim_process.hpp"

#include "r2d/common/log.hpp"
#include "r2d/common/text.hpp"
#include "r2d/common/units.hpp"
#include "r2d/ptu_d48e/driver.hpp"
#include "r2d/transport/serial.hpp"
#include "r2d/transport/tcp.hpp"

#include <catch2/catch.hpp>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <optional>
#include <string>
#include <thread>
#include <vector>

using namespace r2d;
using namespace r2d::ptu_d48e;
using r2d::test_support::Live;
using r2d::test_support::SimProcess;
using namespace std::chrono_literals;
namespace asio = boost::asio;

namespace {

using r2d::units::kPi;
constexpr double kPanDegS = 20.0;
constexpr double kTiltTargetDeg = -5.0;
/// The simulated unit's version text (r2dsim's default).
constexpr const char* kVersion = "Pan-Tilt Controller v3.5.2, (C)2010-2022 Teledyne FLIR, All Rights Reserved";

enum class Link : std::uint8_t { tcp, pty };

/// When the variant's text (banner or power-up text) must have reached the driver.
enum class TextAt : std::uint8_t {
    none,       ///< no such text arrives
    drain,      ///< before the first command
    handshake,  ///< after the drain began sending commands, before ready
};

struct Variant {
    const char* name;
    Link link;
    std::string ptu_keys;  ///< lines of the [ptu] table
    unsigned baud = 9600;
    /// Banner / power-up lines the driver must count (the default texts' lines all look like one).
    std::uint64_t text_lines = 0;
    TextAt text_at = TextAt::none;
    /// Unsolicited text lines the driver must count among them.
    std::uint64_t unsolicited_lines = 0;
    /// Garbage bytes injected through the control socket: during the drain, or after the second
    /// handshake reply.
    std::size_t garbage_in_drain = 0;
    std::size_t garbage_in_handshake = 0;
    /// A second driver connects after the first stopped (TCP: banner_on = "first_connect").
    bool second_connect = false;
};

std::vector<Variant> variants() {
    return {
        {"tcp: factory defaults (echo off, verbose, whole replies, banner on every connect)", Link::tcp, "", 9600, 3,
         TextAt::drain},
        {"tcp: echo on, verbose, replies paced byte by byte, banner on every connect", Link::tcp,
         "tcp_echo = true\ntcp_replies = \"paced\"\n", 9600, 3, TextAt::drain},
        {"tcp: echo on, terse, no banner, latency 4 +- 3 ms", Link::tcp,
         "tcp_echo = true\ntcp_feedback = \"terse\"\nbanner_on = \"never\"\nlatency_ms = 4.0\nlatency_jitter_ms = 3.0\n",
         9600, 0, TextAt::none},
        {"tcp: banner on the first connect only, a second driver after the first, PD adds to the current speed",
         Link::tcp, "banner_on = \"first_connect\"\npd_adds_to = \"current\"\n", 9600, 3, TextAt::drain, 0, 0, 0, true},
        {"tcp: paced at 2400 baud, echo on, garbage during the banner drain", Link::tcp,
         "tcp_echo = true\ntcp_replies = \"paced\"\nbaud = 2400\n", 2400, 3, TextAt::drain, 0, 48},
        {"tcp: garbage during the handshake, latency 2 +- 2 ms", Link::tcp,
         "latency_ms = 2.0\nlatency_jitter_ms = 2.0\n", 9600, 3, TextAt::drain, 0, 0, 48},
        {"pty 9600: factory defaults (echo on, verbose), no power-up text", Link::pty, "", 9600, 0, TextAt::none},
        {"pty 9600: power-up text during the banner drain", Link::pty, "power_up_text_delay_ms = 100.0\n", 9600, 2,
         TextAt::drain},
        {"pty 2400: echo on, verbose, power-up text during the handshake (ED's reply behind it)", Link::pty,
         "baud = 2400\npower_up_text_delay_ms = 600.0\n", 2400, 2, TextAt::handshake},
        {"pty 9600: power-up text so late that ED times out first (the unit then answers both EDs)", Link::pty,
         "power_up_text_delay_ms = 1800.0\n", 9600, 2, TextAt::handshake, 1},
        {"pty 9600: echo off, terse, latency 4 +- 3 ms, PD adds to the current speed", Link::pty,
         "echo = false\nfeedback = \"terse\"\nlatency_ms = 4.0\nlatency_jitter_ms = 3.0\npd_adds_to = \"current\"\n",
         9600, 0, TextAt::none},
        {"pty 9600: unsolicited lines in the power-up text during the handshake, garbage in the drain", Link::pty,
         "power_up_text_delay_ms = 600.0\n"
         "power_up_text = [\"FLIR PAN-TILT UNIT PTU-D48E\", \"Self test passed\", \"Pan axis OK, tilt axis OK\", "
         "\"Initializing...\"]\n",
         9600, 2, TextAt::handshake, 2, 48},
        {"pty 2400: echo off, verbose, garbage during the handshake", Link::pty,
         "baud = 2400\necho = false\n", 2400, 0, TextAt::none, 0, 0, 48},
    };
}

std::string write_config(const Variant& v, const std::string& dir) {
    const std::string path = dir + "/ptu.toml";
    std::ofstream out(path);
    out << "[ptu]\n" << v.ptu_keys;
    return path;
}

/// What the test saw of the connection while it waited for ready.
struct Opening {
    bool ready = false;
    /// From the start of identifying to the first banner / power-up line counted.
    std::optional<std::chrono::milliseconds> first_text_after;
};

/// Waits for ready, injecting the variant's garbage on the way, and watches when text arrives.
Opening await_ready(Live& live, SimProcess& sim, const Variant& v, std::chrono::milliseconds limit) {
    Opening o;
    bool drain_garbage_sent = v.garbage_in_drain == 0, handshake_garbage_sent = v.garbage_in_handshake == 0;
    std::optional<std::chrono::steady_clock::time_point> identifying_since;
    const auto end = std::chrono::steady_clock::now() + limit;
    while (std::chrono::steady_clock::now() < end) {
        const Status s = live.status();
        const auto now = std::chrono::steady_clock::now();
        if (!identifying_since && s.state == State::identifying) identifying_since = now;
        if (identifying_since && !o.first_text_after && s.counters.banner_lines > 0)
            o.first_text_after = std::chrono::duration_cast<std::chrono::milliseconds>(now - *identifying_since);
        if (!drain_garbage_sent && s.state == State::identifying) {
            REQUIRE(sim.control("ptu garbage " + std::to_string(v.garbage_in_drain)).rfind("ok", 0) == 0);
            drain_garbage_sent = true;
        }
        if (!handshake_garbage_sent && s.state == State::identifying && s.counters.commands_ok >= 2) {
            REQUIRE(sim.control("ptu garbage " + std::to_string(v.garbage_in_handshake)).rfind("ok", 0) == 0);
            handshake_garbage_sent = true;
        }
        if (s.state == State::ready && drain_garbage_sent && handshake_garbage_sent) {
            o.ready = true;
            return o;
        }
        std::this_thread::sleep_for(2ms);
    }
    return o;
}

/// The unit's values as the driver read them, against r2dsim's defaults.
void check_unit(const Status& s) {
    CHECK(s.unit_valid);
    CHECK(s.unit.pan_resolution_arcsec == Approx(23.142857));
    CHECK(s.unit.tilt_resolution_arcsec == Approx(11.571429));
    CHECK(s.unit.pan_min == -27067);
    CHECK(s.unit.pan_max == 27067);
    CHECK(s.unit.tilt_min == -27999);
    CHECK(s.unit.tilt_max == 9333);
    CHECK(s.unit.pan_speed_max == 12000);
    CHECK(s.unit.tilt_speed_max == 12000);
    CHECK(s.unit.version == kVersion);
}

std::unique_ptr<transport::Transport> make_transport(asio::io_context& io, const Variant& v, const std::string& endpoint) {
    if (v.link == Link::pty) return std::make_unique<transport::SerialTransport>(io, endpoint, transport::SerialOptions{v.baud, true});
    const auto hp = text::parse_host_port(endpoint);
    if (!hp) throw std::runtime_error("bad endpoint " + endpoint + ": " + hp.error().message);
    return std::make_unique<transport::TcpTransport>(io, hp->host, std::to_string(hp->port));
}

DriverOptions matrix_options(const Variant& v) {
    DriverOptions o = r2d::test_support::e2e_options();
    // What the daemon does: the unit's line rate, whatever the link.
    o.link_baud = v.baud;
    o.pan_acceleration = 20000;  // a short ramp: phi(t) is checked at constant speed
    o.tilt_acceleration = 20000;
    o.tilt_speed = 6000;
    return o;
}

/// phi(t) 100 ms in the past, for `span`, against the truth file (read after the sim stopped).
struct PhiSamples {
    std::vector<std::pair<std::int64_t, PanEstimate>> evals;
};

PhiSamples sample_phi(const Live& live, std::chrono::milliseconds span) {
    PhiSamples p;
    const std::int64_t start = transport::monotonic_now_ns();
    while (transport::monotonic_now_ns() < start + std::chrono::nanoseconds(span).count()) {
        const std::int64_t t = transport::monotonic_now_ns() - 100'000'000;
        if (auto e = live.pan_at(t)) p.evals.emplace_back(t, *e);
        std::this_thread::sleep_for(5ms);
    }
    return p;
}

void check_phi(const PhiSamples& p, const std::vector<r2d::test_support::TruthLine>& truth, const char* name,
               double elapsed_s) {
    REQUIRE(p.evals.size() > 40);
    const double commanded_rad_s = kPanDegS * kPi / 180;
    double sum_sq = 0.0, sum = 0.0, rate_sum = 0.0, worst_deg = 0.0;
    // The speed furthest out relative to its tolerance (r2d::test_support::rate_tolerance_rad_per_s).
    PanEstimate worst_rate;
    worst_rate.rate_rad_per_s = commanded_rad_s;
    double worst_rate_share = 0.0;
    for (const auto& [t, e] : p.evals) {
        const double err = wrap_pi(e.angle_rad - r2d::test_support::truth_at(truth, t));
        sum_sq += err * err;
        sum += err;
        rate_sum += e.rate_rad_per_s;
        worst_deg = std::max(worst_deg, std::abs(err) * 180 / kPi);
        const double share = std::abs(e.rate_rad_per_s - commanded_rad_s) /
                             r2d::test_support::rate_tolerance_rad_per_s(e, commanded_rad_s);
        if (share > worst_rate_share) {
            worst_rate_share = share;
            worst_rate = e;
        }
    }
    const double rms_deg = std::sqrt(sum_sq / static_cast<double>(p.evals.size())) * 180 / kPi;
    const double mean_rate_deg_s = rate_sum / static_cast<double>(p.evals.size()) * 180 / kPi;
    const double mean_deg = sum / static_cast<double>(p.evals.size()) * 180 / kPi;
    std::printf("matrix: %-100s %.1f s, phi RMS %.4f deg, mean %+.4f deg, worst %.4f deg, mean rate %.3f deg/s\n", name,
                elapsed_s, rms_deg, mean_deg, worst_deg, mean_rate_deg_s);
    INFO("phi(t) RMS error " << rms_deg << " deg, worst " << worst_deg << " deg over " << p.evals.size() << " instants");
    INFO("the speed furthest out: " << worst_rate.rate_rad_per_s * 180 / kPi << " +- "
                                    << worst_rate.rate_sigma_rad_per_s * 180 / kPi << " deg/s, "
                                    << worst_rate_share << " of its tolerance");
    CHECK(worst_rate_share <= 1.0);
    CHECK(mean_rate_deg_s == Approx(kPanDegS).epsilon(0.01));
    CHECK(rms_deg < 0.05);
}

/// Pan, tilt goto and back, halt; returns the phi(t) answers taken while panning.
PhiSamples exercise(Live& live) {
    const auto spin = live.run([](PtuDriver& d, PtuDriver::Completion c) { d.pan_continuous(kPanDegS, c); });
    INFO(spin.describe());
    REQUIRE(spin.ok());
    // Past the ramp (about 0.16 s at 20000 positions/s^2), plus the 100 ms by which phi(t) is
    // asked in the past, plus half a fit window of constant-speed samples (a quarter of a second
    // at 2400 baud, where a poll takes ~40 ms).
    const std::uint64_t used = live.status().counters.samples_used;
    std::this_thread::sleep_for(450ms);
    REQUIRE(live.wait([&](const Status& s) { return s.counters.samples_used >= used + 24; }, 3s));
    PhiSamples phi = sample_phi(live, 600ms);

    const auto there = live.run([](PtuDriver& d, PtuDriver::Completion c) { d.move_to_deg(Axis::tilt, kTiltTargetDeg, true, c); });
    INFO(there.describe());
    CHECK(there.ok());
    CHECK(there.value == std::lround(kTiltTargetDeg * 3600 / 11.571429));
    CHECK(live.status().positions.tilt_counts == there.value);
    const auto back = live.run([](PtuDriver& d, PtuDriver::Completion c) { d.move_to(Axis::tilt, 0, true, c); });
    INFO(back.describe());
    CHECK(back.ok());
    CHECK(live.status().positions.tilt_counts == 0);

    const Status spinning = live.status();
    REQUIRE(spinning.pan_velocity.has_value());
    CHECK(*spinning.pan_velocity == std::lround(kPanDegS * 3600 / 23.142857));
    const auto halted = live.run([](PtuDriver& d, PtuDriver::Completion c) { d.halt(c); });
    INFO(halted.describe());
    CHECK(halted.ok());
    return phi;
}

/// The counters after a variant: nothing failed that the variant did not provoke.
void check_counters(const Status& s, const Variant& v, bool first_connection, bool exercised) {
    const bool garbage = v.garbage_in_drain + v.garbage_in_handshake > 0;
    INFO("counters: ok " << s.counters.commands_ok << " device errors " << s.counters.device_errors << " timeouts "
                         << s.counters.timeouts << " retries " << s.counters.retries << " decode errors "
                         << s.counters.decode_errors << " unsolicited " << s.counters.unsolicited_lines << " banner "
                         << s.counters.banner_lines << " handshake failures " << s.counters.handshake_failures
                         << " losses " << s.counters.connection_losses << "; last error: " << s.last_error);
    CHECK(s.state == State::ready);
    CHECK(s.connection == 1);
    CHECK(s.counters.handshake_failures == 0);
    CHECK(s.counters.connection_losses == 0);
    CHECK(s.counters.device_errors == 0);
    if (exercised) CHECK(s.counters.polls > 20);
    CHECK(s.counters.banner_lines == (first_connection ? v.text_lines : 0));
    const std::uint64_t unsolicited = first_connection ? v.unsolicited_lines : 0;
    if (garbage) {
        CHECK(s.counters.decode_errors + s.counters.unsolicited_lines >= 1 + unsolicited);
    } else {
        CHECK(s.counters.decode_errors == 0);
        CHECK(s.counters.unsolicited_lines == unsolicited);
    }
    // A late power-up text may cost ED one timeout (it is answered behind the text); nothing else may.
    if (v.text_at != TextAt::handshake || !first_connection) CHECK(s.counters.timeouts == 0);
    CHECK(s.counters.timeouts <= 1);
}

}  // namespace

TEST_CASE("matrix: the driver reaches ready and behaves against every plausible unit", "[ptu_driver][e2e][matrix]") {
    const auto all = variants();
    const std::size_t index = GENERATE_COPY(range(std::size_t{0}, all.size()));
    const Variant& v = all[index];
    INFO("variant " << index << ": " << v.name);
    log::Capture capture;
    const auto t0 = std::chrono::steady_clock::now();

    const std::string dir = r2d::test_support::temp_path("ptu-matrix");
    std::filesystem::create_directories(dir);
    const std::string truth_path = dir + "/truth.jsonl";
    std::vector<std::string> args{"--config", write_config(v, dir), "--no-tcp", "--pty", dir + "/utm", "--ptu-truth",
                                  truth_path, "--control", dir + "/ctl", "--log-level", "warn"};
    if (v.link == Link::pty) {
        args.insert(args.end(), {"--ptu-pty", dir + "/ptu"});
    } else {
        args.insert(args.end(), {"--ptu-tcp", "127.0.0.1:0"});
    }
    SimProcess sim(R2DSIM_PATH, args);
    const std::string endpoint = sim.ready().field(v.link == Link::pty ? "ptu_pty" : "ptu_tcp");
    REQUIRE_FALSE(endpoint.empty());

    const DriverOptions options = matrix_options(v);
    PhiSamples phi;
    for (int connection = 0; connection < (v.second_connect ? 2 : 1); ++connection) {
        INFO("connection " << connection + 1);
        Live live([&](asio::io_context& io) { return make_transport(io, v, endpoint); }, options);
        const Opening opening = await_ready(live, sim, v, 10s);
        {
            const Status s = live.status();
            INFO("state " << to_string(s.state) << ", last error: " << s.last_error);
            REQUIRE(opening.ready);
        }
        // The drain ends once the link has been quiet for banner_quiet: text that arrives later
        // than that after the open came during the handshake.
        const auto drain_end = options.banner_quiet + 25ms;
        if (connection == 0 && v.text_at != TextAt::none) {
            REQUIRE(opening.first_text_after.has_value());
            INFO("first text line " << opening.first_text_after->count() << " ms after the open");
            if (v.text_at == TextAt::drain) CHECK(*opening.first_text_after < options.banner_quiet);
            else CHECK(*opening.first_text_after > drain_end);
        }
        check_unit(live.status());
        const bool last = connection + 1 == (v.second_connect ? 2 : 1);
        if (last) phi = exercise(live);
        check_counters(live.status(), v, connection == 0, last);
    }
    sim.stop();
    const auto truth = r2d::test_support::read_truth(truth_path);
    std::filesystem::remove_all(dir);
    check_phi(phi, truth, v.name, std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
}
