// The PTU driver against a scripted peer: handshake from the factory defaults (echo on,
// verbose) after a banner, limits read from the unit, polling stamps, retry once then
// reconnect, typed `!` errors, limit events, unsolicited text, tilt moves with await.
#include "scripted_ptu.hpp"

#include "r2d/common/log.hpp"
#include "r2d/common/units.hpp"
#include "r2d/ptu_d48e/driver.hpp"

#include <boost/asio/io_context.hpp>
#include <catch2/catch.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <functional>
#include <vector>
#include <limits>
#include <memory>

using namespace r2d;
using namespace r2d::ptu_d48e;
using r2d::test::ScriptedPtu;
using namespace std::chrono_literals;

namespace {

class Harness {
public:
    explicit Harness(DriverOptions o = fast_options(), std::shared_ptr<ScriptedPtu::Shared> s = std::make_shared<ScriptedPtu::Shared>())
        : shared(std::move(s)) {
        auto t = std::make_unique<ScriptedPtu>(io, shared);
        peer = t.get();
        driver = std::make_unique<PtuDriver>(io, std::move(t), o,
                                             [this](State st, const std::string&) { states.push_back(st); },
                                             [this](Axis a) { limits.push_back(a); });
    }
    ~Harness() {
        driver.reset();
        io.restart();
        io.poll();
    }
    static DriverOptions fast_options() {
        DriverOptions o;
        o.banner_quiet = 50ms;
        o.banner_max = 500ms;
        o.query_timeout = 200ms;
        o.poll_timeout = 200ms;
        o.poll_period = 20ms;
        o.backoff_initial = 50ms;
        o.backoff_max = 200ms;
        o.max_sample_rtt = 100ms;
        return o;
    }
    bool run_until(const std::function<bool()>& done, std::chrono::milliseconds limit = 10s) {
        const auto end = std::chrono::steady_clock::now() + limit;
        while (std::chrono::steady_clock::now() < end) {
            io.restart();
            io.run_for(5ms);
            if (done()) return true;
        }
        return done();
    }
    bool start_ready() {
        driver->start();
        return run_until([&] { return driver->status().state == State::ready; });
    }
    std::size_t count_received(const std::string& tok) const {
        return static_cast<std::size_t>(std::count(shared->received.begin(), shared->received.end(), tok));
    }

    boost::asio::io_context io;
    std::shared_ptr<ScriptedPtu::Shared> shared;
    ScriptedPtu* peer = nullptr;
    std::unique_ptr<PtuDriver> driver;
    std::vector<State> states;
    std::vector<Axis> limits;
};

using r2d::units::kPi;

}  // namespace

TEST_CASE("handshake: banner drained, echo and verbose turned off, everything read from the unit", "[ptu_driver]") {
    log::Capture capture;
    auto shared = std::make_shared<ScriptedPtu::Shared>();
    shared->pan_min = -12345;
    shared->tilt_max = 4321;
    Harness h(Harness::fast_options(), shared);
    REQUIRE(h.start_ready());
    const Status s = h.driver->status();
    CHECK(s.unit_valid);
    CHECK(s.unit.pan_resolution_arcsec == Approx(23.142857));
    CHECK(s.unit.tilt_resolution_arcsec == Approx(11.571429));
    CHECK(s.unit.pan_min == -12345);  // never hard-coded
    CHECK(s.unit.pan_max == 27067);
    CHECK(s.unit.tilt_min == -27999);
    CHECK(s.unit.tilt_max == 4321);
    CHECK(s.unit.pan_speed_max == 12000);
    CHECK(s.unit.version.find("Pan-Tilt Controller") != std::string::npos);
    CHECK(s.counters.banner_lines >= 2);
    CHECK(s.counters.decode_errors == 0);
    CHECK_FALSE(h.shared->echo);
    CHECK_FALSE(h.shared->verbose);
    // The first three commands, in this order.
    REQUIRE(h.shared->received.size() >= 3);
    CHECK(h.shared->received[0] == "ED");
    CHECK(h.shared->received[1] == "FT");
    CHECK(h.shared->received[2] == "CI");
    CHECK(h.count_received("PCE") == 1);
    CHECK(h.states.front() == State::opening);
}

TEST_CASE("handshake with a verbose unit that keeps echoing still reads every value", "[ptu_driver]") {
    log::Capture capture;
    auto shared = std::make_shared<ScriptedPtu::Shared>();
    // A unit that ignores ED and FT: echo and verbose stay on.
    shared->overrides["ED"] = "*\r\n";
    shared->overrides["FT"] = "*\r\n";
    Harness h(Harness::fast_options(), shared);
    REQUIRE(h.start_ready());
    CHECK(h.shared->echo);
    CHECK(h.shared->verbose);
    const Status s = h.driver->status();
    CHECK(s.unit.pan_max == 27067);
    CHECK(s.unit.tilt_min == -27999);
    CHECK(h.run_until([&] { return h.driver->status().positions.pan_counts.has_value(); }));
}

TEST_CASE("configured speeds and accelerations are sent after the queries", "[ptu_driver]") {
    log::Capture capture;
    DriverOptions o = Harness::fast_options();
    o.pan_speed = 4000;
    o.tilt_speed = 1500;
    o.pan_acceleration = 3000;
    o.tilt_acceleration = 2500;
    Harness h(o);
    REQUIRE(h.start_ready());
    CHECK(h.count_received("PS4000") == 1);
    CHECK(h.count_received("TS1500") == 1);
    CHECK(h.count_received("PA3000") == 1);
    CHECK(h.count_received("TA2500") == 1);
}

TEST_CASE("polling: each reply stamped at the midpoint of its interval, wire times removed", "[ptu_driver]") {
    log::Capture capture;
    auto shared = std::make_shared<ScriptedPtu::Shared>();
    Harness h(Harness::fast_options(), shared);
    REQUIRE(h.start_ready());
    REQUIRE(h.run_until([&] { return h.driver->status().counters.polls >= 5; }));
    const Status s = h.driver->status();
    REQUIRE(s.positions.pan_counts);
    CHECK(*s.positions.pan_counts == 0);
    // The latest pan poll: its write time is in the peer's log; the reply is stamped 12 ms later.
    // Terse reply "* 0\r\n" is 5 bytes, request "PP " 3.
    bool matched = false;
    const auto expect_for = [&](std::int64_t w) {
        return poll_stamp(w, w + shared->reply_latency_ns, 3, 5, 9600, 9600).host_ns;
    };
    for (const auto w : shared->write_ns) matched = matched || (expect_for(w) == s.positions.pan_host_ns);
    CHECK(matched);
    CHECK(s.counters.samples_used >= 5);
}

TEST_CASE("the model follows a scripted constant-speed pan through the driver", "[ptu_driver]") {
    log::Capture capture;
    auto shared = std::make_shared<ScriptedPtu::Shared>();
    const std::int64_t t0 = transport::monotonic_now_ns();
    const double rate_counts_per_s = -20.0 * 3600.0 / (162.0 / 7.0);  // -20 deg/s
    shared->pan_counts = [t0, rate_counts_per_s](std::int64_t t) {
        const double c = std::floor(20000.0 + rate_counts_per_s * static_cast<double>(t - t0) * 1e-9 + 0.5);
        double m = std::fmod(c + 28000.0, 56000.0);
        if (m < 0) m += 56000.0;
        return static_cast<std::int64_t>(m) - 28000;
    };
    // The unit reads its position exactly at the stamp the driver will compute.
    shared->reply_latency_ns = 20'000'000;
    const std::int64_t lo = 3 * 1'041'666, hi = 20'000'000 - 9 * 1'041'666;
    shared->read_delay_ns = lo + (hi - lo) / 2;  // "* 19876\r\n": 9 bytes while the count keeps 5 digits
    Harness h(Harness::fast_options(), shared);
    REQUIRE(h.start_ready());
    REQUIRE(h.run_until([&] { return h.driver->status().counters.samples_used >= 20; }));
    const std::int64_t newest = h.driver->status().positions.pan_host_ns;
    const auto e = h.driver->pan_at(newest - 50'000'000);
    REQUIRE(e);
    const double truth_counts = 20000.0 + rate_counts_per_s * static_cast<double>(newest - 50'000'000 - t0) * 1e-9;
    const double truth_rad = truth_counts * 2 * kPi / 56000.0;
    INFO("error " << wrap_pi(e->angle_rad - truth_rad) * 180 / kPi << " deg, sigma " << e->sigma_rad * 180 / kPi
                  << " rate " << e->rate_rad_per_s * 180 / kPi << " samples " << e->samples_used << " rejected " << h.driver->status().counters.samples_rejected);
    CHECK(std::abs(wrap_pi(e->angle_rad - truth_rad)) * 180 / kPi < 0.005);
    CHECK(e->rate_rad_per_s * 180 / kPi == Approx(-20.0).epsilon(0.01));
}

TEST_CASE("a reply that arrives whole is stamped without the line's wire time", "[ptu_driver]") {
    // A network interface that sends each reply in one segment, 1 ms after the request: the
    // unit read its position within that millisecond. Taking the reply for a 9600 baud line's
    // (its 9 bytes 9.4 ms on the wire) would stamp it before the request was even sent.
    log::Capture capture;
    auto shared = std::make_shared<ScriptedPtu::Shared>();
    const std::int64_t t0 = transport::monotonic_now_ns();
    const double rate_counts_per_s = 20.0 * 3600.0 / (162.0 / 7.0);
    shared->pan_counts = [t0, rate_counts_per_s](std::int64_t t) {
        return static_cast<std::int64_t>(std::floor(10000.0 + rate_counts_per_s * static_cast<double>(t - t0) * 1e-9 + 0.5));
    };
    shared->reply_byte_ns = 0;
    shared->reply_latency_ns = 1'000'000;
    shared->read_delay_ns = 500'000;  // the midpoint of write .. reply
    DriverOptions o = Harness::fast_options();
    o.request_paced = false;  // as the daemon sets it over TCP; the link rate stays 9600
    Harness h(o, shared);
    REQUIRE(h.start_ready());
    REQUIRE(h.run_until([&] { return h.driver->status().counters.samples_used >= 20; }));
    const Status s = h.driver->status();
    const auto written = std::find_if(shared->write_ns.begin(), shared->write_ns.end(),
                                      [&](std::int64_t w) { return w + 500'000 == s.positions.pan_host_ns; });
    CHECK(written != shared->write_ns.end());
    const std::int64_t at = s.positions.pan_host_ns - 50'000'000;
    const auto e = h.driver->pan_at(at);
    REQUIRE(e);
    const double truth_rad = (10000.0 + rate_counts_per_s * static_cast<double>(at - t0) * 1e-9) * 2 * kPi / 56000.0;
    INFO("error " << wrap_pi(e->angle_rad - truth_rad) * 180 / kPi << " deg");
    CHECK(std::abs(wrap_pi(e->angle_rad - truth_rad)) * 180 / kPi < 0.005);
}

TEST_CASE("back-to-back polls on a link that answers at once stay min_poll_interval apart", "[ptu_driver]") {
    // Unthrottled, a unit answering within 50 us would be polled ~20000 times a second, and
    // the model's 12 samples would span under a millisecond.
    log::Capture capture;
    auto shared = std::make_shared<ScriptedPtu::Shared>();
    shared->reply_byte_ns = 0;
    shared->reply_latency_ns = 50'000;
    DriverOptions o = Harness::fast_options();
    o.poll_period = 0ms;
    o.min_poll_interval = 5ms;
    Harness h(o, shared);
    REQUIRE(h.start_ready());
    const std::uint64_t polls0 = h.driver->status().counters.polls;
    const auto t0 = std::chrono::steady_clock::now();
    h.run_until([] { return false; }, 500ms);
    const double elapsed_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const std::uint64_t polls = h.driver->status().counters.polls - polls0;
    INFO(polls << " polls in " << elapsed_s << " s");
    CHECK(polls >= static_cast<std::uint64_t>(elapsed_s / 0.005 * 0.5));
    CHECK(static_cast<double>(polls) <= elapsed_s / 0.005 + 2);
    // Consecutive PP writes about 5 ms apart. The interval runs from the driver's decision to
    // send, so a write the scheduler delayed (a loaded machine, a sanitizer build) is followed by
    // a shorter gap, and a few gaps may be short for that reason alone. Unthrottled polling, or
    // polls sent in bursts, would make half the gaps or more ~50 us: the lower quartile of the
    // gaps tells the two apart however loaded the machine.
    std::vector<std::int64_t> gaps_ns;
    std::int64_t last_pp = 0;
    for (std::size_t i = 0; i < shared->received.size() && i < shared->write_ns.size(); ++i) {
        if (shared->received[i] != "PP") continue;
        if (last_pp != 0) gaps_ns.push_back(shared->write_ns[i] - last_pp);
        last_pp = shared->write_ns[i];
    }
    REQUIRE(gaps_ns.size() >= 10);
    std::sort(gaps_ns.begin(), gaps_ns.end());
    const std::int64_t lower_quartile_ns = gaps_ns[gaps_ns.size() / 4];
    INFO("gaps: shortest " << gaps_ns.front() << " ns, lower quartile " << lower_quartile_ns << " ns, median "
                           << gaps_ns[gaps_ns.size() / 2] << " ns");
    CHECK(lower_quartile_ns >= 2'500'000);
}

TEST_CASE("on a paced line the next command waits for the reply's line end to clear", "[ptu_driver]") {
    // The decoder completes a reply at its CR; the LF is then still on the wire for a byte time,
    // and a command sent at once would be answered only after it: its reply would start a byte
    // late, and the poll's stamp interval would be a byte wider than the unit's reading.
    log::Capture capture;
    auto shared = std::make_shared<ScriptedPtu::Shared>();
    shared->reply_latency_ns = 200'000;
    DriverOptions o = Harness::fast_options();
    o.poll_period = 0ms;
    o.min_poll_interval = 0ms;
    Harness h(o, shared);
    REQUIRE(h.start_ready());
    const std::size_t from = shared->write_ns.size();
    REQUIRE(h.run_until([&] { return shared->write_ns.size() >= from + 20; }));
    std::int64_t closest = std::numeric_limits<std::int64_t>::max();
    for (std::size_t i = from + 1; i < shared->write_ns.size(); ++i)
        closest = std::min(closest, shared->write_ns[i] - shared->write_ns[i - 1]);
    INFO("closest writes " << closest << " ns apart");
    CHECK(closest >= 1'041'666);  // one byte at 9600 baud
}

TEST_CASE("a lost reply is retried once, two in a row reconnect", "[ptu_driver]") {
    log::Capture capture;
    auto shared = std::make_shared<ScriptedPtu::Shared>();
    SECTION("one lost reply: retried, no reconnect") {
        shared->drop_replies["PR"] = 1;
        Harness h(Harness::fast_options(), shared);
        REQUIRE(h.start_ready());
        const Status s = h.driver->status();
        CHECK(s.counters.timeouts == 1);
        CHECK(s.counters.retries == 1);
        CHECK(s.counters.connection_losses + s.counters.handshake_failures == 0);
        CHECK(h.count_received("PR") == 2);
        CHECK(shared->opens == 1);
    }
    SECTION("two lost replies: the connection is re-established") {
        shared->drop_replies["PR"] = 2;
        Harness h(Harness::fast_options(), shared);
        REQUIRE(h.start_ready());
        const Status s = h.driver->status();
        CHECK(s.counters.timeouts == 2);
        CHECK(s.counters.handshake_failures == 1);
        CHECK(s.counters.reconnects == 1);
        CHECK(shared->opens == 2);
        CHECK(std::find(h.states.begin(), h.states.end(), State::backoff) != h.states.end());
    }
    SECTION("lost polls while ready: retry, then reconnect and polling resumes") {
        Harness h(Harness::fast_options(), shared);
        REQUIRE(h.start_ready());
        REQUIRE(h.run_until([&] { return h.driver->status().counters.polls >= 3; }));
        shared->drop_replies["PP"] = 2;
        REQUIRE(h.run_until([&] { return h.driver->status().counters.reconnects == 1; }));
        const auto polls = h.driver->status().counters.polls;
        REQUIRE(h.run_until([&] { return h.driver->status().counters.polls >= polls + 3; }));
        const Status s = h.driver->status();
        CHECK(s.counters.connection_losses == 1);
        CHECK(s.counters.timeouts == 2);
        CHECK(s.connection == 2);
    }
}

TEST_CASE("a unit too busy to answer the first command answers it twice: the second answer is not the next reply", "[ptu_driver]") {
    // Still powering up when the port opens: ED times out, is sent again, and then the unit
    // answers both EDs back to back. Taken for FT's reply, the second answer would put every
    // later reply one command out of step (V's text read as PR's resolution).
    log::Capture capture;
    auto shared = std::make_shared<ScriptedPtu::Shared>();
    shared->busy_after_open = 350ms;
    shared->reply_byte_ns = 0;  // whole replies: nothing holds the next command back by chance
    Harness h(Harness::fast_options(), shared);
    REQUIRE(h.start_ready());
    const Status s = h.driver->status();
    INFO("last error: " << s.last_error);
    CHECK(s.counters.handshake_failures == 0);
    CHECK(s.connection == 1);
    CHECK(s.counters.timeouts == 1);
    CHECK(s.counters.retries == 1);
    CHECK(s.counters.decode_errors == 0);
    CHECK(s.counters.unsolicited_lines == 2);  // the banner's "* Firmware" line, the second "*" to ED
    CHECK(h.count_received("ED") == 2);
    CHECK(s.unit.pan_resolution_arcsec == Approx(23.142857));
    CHECK(s.unit.version.find("Pan-Tilt Controller") != std::string::npos);
    CHECK(s.unit.pan_max == 27067);
}

namespace {
/// A ready driver without polling (the test's commands are the only traffic), replies whole.
struct QuietLink {
    std::shared_ptr<ScriptedPtu::Shared> shared = std::make_shared<ScriptedPtu::Shared>();
    Harness h{options(), with_whole_replies(shared)};
    std::vector<CommandResult> results;
    static DriverOptions options() {
        DriverOptions o = Harness::fast_options();
        o.poll = false;
        return o;
    }
    static std::shared_ptr<ScriptedPtu::Shared> with_whole_replies(std::shared_ptr<ScriptedPtu::Shared> s) {
        s->reply_byte_ns = 0;
        return s;
    }
    PtuDriver::Completion keep() {
        return [this](const CommandResult& r) { results.push_back(r); };
    }
};
}  // namespace

TEST_CASE("a reply that comes after its timeout is its own command's, never the next command's", "[ptu_driver][resync]") {
    // The unit is 250 ms late with the next two replies (the query timeout is 200 ms): the first
    // command's reply comes after its timeout, and the reply to what the driver sends next comes
    // 250 ms after that. Sent again at the timeout and taken with its first reply, the command's
    // second reply would land where the next command's belongs.
    log::Capture capture;
    QuietLink q;
    REQUIRE(q.h.start_ready());
    const auto markers_before = q.h.count_received("V");
    const auto px_before = q.h.count_received("PX");  // the handshake read the limits
    q.shared->late_replies = 2;
    q.shared->late_by = 250ms;
    SECTION("a value query") {
        q.h.driver->raw("PX", 200ms, q.keep());
        q.h.driver->raw("TX", 200ms, q.keep());
        REQUIRE(q.h.run_until([&] { return q.results.size() == 2; }));
        CHECK(q.results[0].ok());
        CHECK(q.results[0].value == 27067);
        CHECK(q.results[1].ok());
        CHECK(q.results[1].value == 9333);
        CHECK(q.h.count_received("PX") == px_before + 1);
    }
    SECTION("a move") {
        q.h.driver->move_to(Axis::tilt, -1000, false, q.keep());
        q.h.driver->raw("TN", 200ms, q.keep());
        REQUIRE(q.h.run_until([&] { return q.results.size() == 2; }));
        CHECK(q.results[0].ok());
        CHECK(q.results[0].command == "TP-1000");
        CHECK(q.results[1].ok());
        CHECK(q.results[1].value == -27999);
        CHECK(q.h.count_received("TP-1000") == 1);  // its late "*" was its answer: not sent again
    }
    const Status s = q.h.driver->status();
    CHECK(s.counters.timeouts == 1);
    CHECK(s.counters.resyncs == 1);
    CHECK(s.counters.late_replies == 1);
    CHECK(s.counters.retries == 0);
    CHECK(s.counters.unsolicited_lines == 1);  // the banner's "* Firmware" line only
    CHECK(s.counters.decode_errors == 0);
    CHECK(s.counters.connection_losses == 0);
    CHECK(q.h.count_received("V") == markers_before + 1);
}

TEST_CASE("a late poll's count is kept as a reading but never feeds the pan model", "[ptu_driver][resync]") {
    log::Capture capture;
    auto shared = std::make_shared<ScriptedPtu::Shared>();
    shared->reply_byte_ns = 0;
    // 20 deg/s from the start: every count differs, so a reply credited to the wrong poll shows.
    shared->pan_counts = [](std::int64_t host_ns) { return static_cast<std::int64_t>(host_ns / 1'000'000) * 3; };
    Harness h(Harness::fast_options(), shared);
    REQUIRE(h.start_ready());
    REQUIRE(h.run_until([&] { return h.driver->status().counters.polls >= 5; }));
    const Status before = h.driver->status();
    shared->late_replies = 1;
    shared->late_by = 250ms;
    REQUIRE(h.run_until([&] { return h.driver->status().counters.resyncs == 1 && h.driver->status().counters.polls >= before.counters.polls + 10; }));
    const Status s = h.driver->status();
    CHECK(s.counters.late_replies == 1);
    CHECK(s.counters.retries == 0);
    CHECK(s.counters.samples_rejected == before.counters.samples_rejected + 1);
    CHECK(s.counters.connection_losses == 0);
    CHECK(s.counters.decode_errors == 0);
}

TEST_CASE("a lost reply: the marker's answer alone comes, and the command is sent once more", "[ptu_driver][resync]") {
    log::Capture capture;
    QuietLink q;
    REQUIRE(q.h.start_ready());
    const auto px_before = q.h.count_received("PX");
    q.shared->drop_replies["PX"] = 1;
    q.h.driver->raw("PX", 200ms, q.keep());
    REQUIRE(q.h.run_until([&] { return q.results.size() == 1; }));
    CHECK(q.results[0].value == 27067);
    const Status s = q.h.driver->status();
    CHECK(s.counters.resyncs == 1);
    CHECK(s.counters.late_replies == 0);
    CHECK(s.counters.retries == 1);
    CHECK(q.h.count_received("PX") == px_before + 2);
}

TEST_CASE("V itself late: the marker is PR, and V's late text is still V's answer", "[ptu_driver][resync]") {
    log::Capture capture;
    QuietLink q;
    REQUIRE(q.h.start_ready());
    q.shared->late_replies = 1;
    q.shared->late_by = 250ms;
    q.h.driver->raw("V", 200ms, q.keep());
    q.h.driver->raw("PN", 200ms, q.keep());
    REQUIRE(q.h.run_until([&] { return q.results.size() == 2; }));
    CHECK(q.results[0].ok());
    CHECK(q.results[0].text.find("Pan-Tilt Controller") == 0);
    CHECK(q.results[1].value == -27067);
    CHECK(q.h.driver->status().counters.late_replies == 1);
    CHECK(q.h.count_received("PR") == 2);  // the handshake's and the marker
}

TEST_CASE("no answer to the marker either: the connection is re-established and the command fails", "[ptu_driver][resync]") {
    log::Capture capture;
    QuietLink q;
    REQUIRE(q.h.start_ready());
    q.shared->drop_replies["PX"] = 1;
    q.shared->drop_replies["V"] = 1;
    q.h.driver->raw("PX", 200ms, q.keep());
    REQUIRE(q.h.run_until([&] { return q.results.size() == 1; }));
    CHECK(q.results[0].error == CommandErrorKind::timeout);
    REQUIRE(q.h.run_until([&] { return q.h.driver->status().counters.reconnects == 1; }));
    CHECK(q.h.driver->status().counters.timeouts == 2);
}

namespace {
/// A unit on a slow line, in real time: each byte 5 ms after the previous (2000 baud), the first
/// 2 ms after the request; the driver told the rate. The handshake takes about 0.8 s.
std::pair<std::shared_ptr<ScriptedPtu::Shared>, DriverOptions> slow_line() {
    auto shared = std::make_shared<ScriptedPtu::Shared>();
    shared->real_time = true;
    shared->reply_latency_ns = 2'000'000;
    shared->reply_byte_ns = 5'000'000;
    DriverOptions o = Harness::fast_options();  // 200 ms query timeout
    o.link_baud = 2000;
    o.banner_quiet = 10ms;
    return {shared, o};
}
}  // namespace

TEST_CASE("a reply still arriving on a slow line is not timed out", "[ptu_driver]") {
    // V's reply (58 bytes here) takes 290 ms, longer than the query timeout (at 600 baud, the
    // slowest rate r2dlidard accepts, the real one takes 1.3 s against 1 s): while its bytes keep
    // coming the driver waits, instead of sending V again and reading the reply twice.
    log::Capture capture;
    auto [shared, o] = slow_line();
    o.poll = false;
    Harness h(o, shared);
    REQUIRE(h.start_ready());
    const Status s = h.driver->status();
    INFO("last error: " << s.last_error);
    CHECK(s.counters.timeouts == 0);
    CHECK(s.counters.retries == 0);
    CHECK(h.count_received("V") == 1);
    CHECK(s.unit.version == "Pan-Tilt Controller v3.5.2, (C)2010-2022 Teledyne FLIR");
}

TEST_CASE("on a slow line polls feed the model: their wire time is no stall", "[ptu_driver]") {
    // "* 0\r" takes 20 ms at 2000 baud, more than max_sample_rtt here (at 600 baud a poll's
    // reply takes 167 ms, more than the default 100 ms): only what is left of the round trip
    // once the wire times are off it says whether the reply was held up.
    log::Capture capture;
    auto [shared, o] = slow_line();
    o.max_sample_rtt = 10ms;
    Harness h(o, shared);
    REQUIRE(h.start_ready());
    REQUIRE(h.run_until([&] { return h.driver->status().counters.polls >= 10; }, 5s));
    const Status s = h.driver->status();
    CHECK(s.counters.samples_used >= 8);
    CHECK(s.counters.samples_rejected <= 2);
}

TEST_CASE("open failures back off and retry", "[ptu_driver]") {
    log::Capture capture;
    auto shared = std::make_shared<ScriptedPtu::Shared>();
    shared->refuse_opens = 3;
    Harness h(Harness::fast_options(), shared);
    REQUIRE(h.start_ready());
    CHECK(h.driver->status().counters.open_failures == 3);
    CHECK(h.driver->status().counters.reconnects == 1);
}

TEST_CASE("a good connection resets the backoff that refused opens had grown", "[ptu_driver]") {
    log::Capture capture;
    auto shared = std::make_shared<ScriptedPtu::Shared>();
    // 50, 100, 200, 400, 800, 1600 ms: without a reset the next delay would be the 3 s maximum.
    shared->refuse_opens = 6;
    DriverOptions o = Harness::fast_options();
    o.backoff_max = 3000ms;
    o.good_connection = 200ms;
    Harness h(o, shared);
    REQUIRE(h.start_ready());
    const auto ready_at = std::chrono::steady_clock::now();
    REQUIRE(h.run_until([&] {
        return std::chrono::steady_clock::now() - ready_at > 400ms && h.driver->status().counters.polls >= 3;
    }));
    h.peer->unplug();
    const auto unplugged_at = std::chrono::steady_clock::now();
    REQUIRE(h.run_until([&] {
        const auto s = h.driver->status();
        return s.counters.reconnects == 2 && s.state == State::ready;
    }));
    // The first backoff (50 ms) plus the handshake, far below the 3 s it would otherwise wait.
    CHECK(std::chrono::steady_clock::now() - unplugged_at < 2000ms);
    CHECK(h.driver->status().counters.open_failures == 6);
}

TEST_CASE("unplug: end of stream, reconnect, ready again", "[ptu_driver]") {
    log::Capture capture;
    Harness h;
    REQUIRE(h.start_ready());
    REQUIRE(h.run_until([&] { return h.driver->status().counters.polls >= 2; }));
    h.peer->unplug();
    REQUIRE(h.run_until([&] {
        const auto s = h.driver->status();
        return s.counters.reconnects == 1 && s.state == State::ready;
    }));
    CHECK(h.driver->status().counters.connection_losses == 1);
    CHECK(h.shared->opens == 2);
}

TEST_CASE("device (!) replies become typed errors naming the command and the unit's text", "[ptu_driver]") {
    log::Capture capture;
    Harness h;
    REQUIRE(h.start_ready());
    std::optional<CommandResult> result;
    h.driver->move_to(Axis::tilt, 20000, false, [&](const CommandResult& r) { result = r; });
    REQUIRE(h.run_until([&] { return result.has_value(); }));
    CHECK(result->error == CommandErrorKind::device);
    CHECK(result->command == "TP20000");
    CHECK(result->text == "Maximum allowable Tilt position is 9333");
    CHECK(result->device.error == ptu::DeviceError::max_position);
    CHECK(result->device.axis == Axis::tilt);
    CHECK(result->device.bound == 9333);
    CHECK(result->describe() == "TP20000 refused by the unit: Maximum allowable Tilt position is 9333");
    CHECK(h.driver->status().counters.device_errors == 1);
    CHECK(h.driver->status().state == State::ready);  // not a connection fault
    result.reset();
    h.driver->raw("XYZZY", 200ms, [&](const CommandResult& r) { result = r; });
    REQUIRE(h.run_until([&] { return result.has_value(); }));
    CHECK(result->device.error == ptu::DeviceError::illegal_command);
}

TEST_CASE("reset: the limit pieces belong to the reply, not to limit events", "[ptu_driver]") {
    log::Capture capture;
    auto shared = std::make_shared<ScriptedPtu::Shared>();
    shared->overrides["RS"] = "!T!T!P!P*\r\n";
    Harness h(Harness::fast_options(), shared);
    REQUIRE(h.start_ready());
    std::optional<CommandResult> result;
    h.driver->reset(ptu::ResetTarget::both_at_once, [&](const CommandResult& r) { result = r; });
    REQUIRE(h.run_until([&] { return result.has_value(); }));
    CHECK(result->ok());
    CHECK(result->command == "RS");
    CHECK(h.driver->status().counters.pan_limit_events == 0);
    CHECK(h.driver->status().counters.tilt_limit_events == 0);
}

TEST_CASE("an essential handshake query refused ends the attempt", "[ptu_driver]") {
    log::Capture capture;
    auto shared = std::make_shared<ScriptedPtu::Shared>();
    shared->errors["TR"] = "Illegal Command Entered";
    DriverOptions o = Harness::fast_options();
    o.reconnect = false;
    Harness h(o, shared);
    h.driver->start();
    REQUIRE(h.run_until([&] { return h.driver->status().state == State::stopped; }));
    const Status s = h.driver->status();
    CHECK(s.counters.handshake_failures == 1);
    CHECK(s.last_error.find("TR refused by the unit: Illegal Command Entered") != std::string::npos);
}

TEST_CASE("limit events are counted and reported, unsolicited text is counted", "[ptu_driver]") {
    log::Capture capture;
    Harness h;
    REQUIRE(h.start_ready());
    h.peer->inject("!P\r\n");
    h.peer->inject("!T\r\n");
    h.peer->inject("!P\r\n");
    h.shared->after_next_reply = "independent (default) speed control mode\r\n";
    REQUIRE(h.run_until([&] { return h.limits.size() == 3 && h.driver->status().counters.unsolicited_lines >= 1; }));
    const Status s = h.driver->status();
    CHECK(s.counters.pan_limit_events == 2);
    CHECK(s.counters.tilt_limit_events == 1);
    CHECK(h.limits[0] == Axis::pan);
    CHECK(h.limits[1] == Axis::tilt);
    CHECK(s.state == State::ready);
    CHECK(capture.count("hit a limit", log::Level::warn) >= 1);
}

TEST_CASE("tilt move with await: A when pan is still, polling while pan spins", "[ptu_driver]") {
    log::Capture capture;
    Harness h;
    REQUIRE(h.start_ready());
    std::optional<CommandResult> moved;
    h.driver->move_to(Axis::tilt, -2000, true, [&](const CommandResult& r) { moved = r; });
    REQUIRE(h.run_until([&] { return moved.has_value(); }));
    CHECK(moved->ok());
    CHECK(h.count_received("TP-2000") == 1);
    CHECK(h.count_received("A") == 1);
    // A blocked the link: no reading during the move, at rest at the target from A's reply on
    // (the peer stamps a reply reply_latency_ns after its request: look a little later).
    const std::int64_t after_a_ns = transport::monotonic_now_ns() + 100'000'000;
    const auto tilt_after_a = h.driver->tilt_at(after_a_ns);
    REQUIRE(tilt_after_a);
    CHECK(tilt_after_a->still);
    CHECK(tilt_after_a->angle_rad == Approx(-2000 * units::arcsec_to_rad(11.571429)).epsilon(1e-6));

    std::optional<CommandResult> spun;
    h.driver->pan_continuous(20.0, [&](const CommandResult& r) { spun = r; });
    REQUIRE(h.run_until([&] { return spun.has_value(); }));
    REQUIRE(spun->ok());
    CHECK(h.count_received("CV") == 1);
    CHECK(h.count_received("PS3111") == 1);  // 20 deg/s at 23.142857"/count
    CHECK(h.driver->status().pan_velocity == 3111);

    moved.reset();
    const std::int64_t move_ns = transport::monotonic_now_ns();
    h.driver->move_to_deg(Axis::tilt, 10.0, true, [&](const CommandResult& r) { moved = r; });
    REQUIRE(h.run_until([&] { return moved.has_value(); }));
    CHECK(moved->ok());
    CHECK(moved->value == 3111);  // 10 deg at 11.571429"/count
    CHECK(h.count_received("A") == 1);  // no A while pan spins
    CHECK(h.count_received("TP") >= 2);
    // Between the command and the reading at the target the tilt was moving (or not known).
    int moving_instants = 0;
    for (std::int64_t t = move_ns; t < transport::monotonic_now_ns(); t += 1'000'000) {
        const auto e = h.driver->tilt_at(t);
        if (!e || !e->still) ++moving_instants;
    }
    CHECK(moving_instants >= 5);
    const auto at_target = h.driver->tilt_at(transport::monotonic_now_ns() + 100'000'000);
    REQUIRE(at_target);
    CHECK(at_target->still);
    CHECK(at_target->angle_rad == Approx(units::deg_to_rad(10.0)).margin(units::arcsec_to_rad(11.571429)));

    std::optional<CommandResult> halted;
    h.driver->halt([&](const CommandResult& r) { halted = r; });
    REQUIRE(h.run_until([&] { return halted.has_value(); }));
    CHECK(halted->ok());
    CHECK(h.count_received("H") == 1);
    CHECK_FALSE(h.driver->status().pan_velocity.has_value());
}

TEST_CASE("the pan velocity is re-applied after a reconnect", "[ptu_driver]") {
    log::Capture capture;
    Harness h;
    REQUIRE(h.start_ready());
    std::optional<CommandResult> spun;
    h.driver->pan_continuous(-10.0, [&](const CommandResult& r) { spun = r; });
    REQUIRE(h.run_until([&] { return spun.has_value(); }));
    CHECK(h.count_received("PS-1556") == 1);
    h.peer->unplug();
    REQUIRE(h.run_until([&] { return h.driver->status().counters.reconnects == 1 && h.driver->status().state == State::ready; }));
    CHECK(h.count_received("PS-1556") == 2);
    CHECK(h.count_received("CV") == 2);
}

TEST_CASE("commands queued before ready run once ready, stop fails what is left", "[ptu_driver]") {
    log::Capture capture;
    Harness h;
    std::optional<CommandResult> r1, r2;
    h.driver->set_speed(Axis::pan, 2000, [&](const CommandResult& r) { r1 = r; });
    h.driver->start();
    REQUIRE(h.run_until([&] { return r1.has_value(); }));
    CHECK(r1->ok());
    CHECK(h.driver->status().state == State::ready);
    h.shared->drop_replies["TA77"] = 5;
    h.driver->set_acceleration(Axis::tilt, 77, [&](const CommandResult& r) { r2 = r; });
    h.driver->stop();
    REQUIRE(r2.has_value());
    CHECK(r2->error == CommandErrorKind::stopped);
    CHECK(h.driver->status().state == State::absent);
}

TEST_CASE("invalid options stop the driver with a reason", "[ptu_driver]") {
    log::Capture capture;
    DriverOptions o = Harness::fast_options();
    o.pan_acceleration = 0;
    Harness h(o);
    h.driver->start();
    CHECK(h.driver->status().state == State::stopped);
    CHECK(h.driver->status().last_error.find("accelerations") != std::string::npos);
}

TEST_CASE("retry_now ends the backoff wait at once and does nothing in other states", "[ptu_driver][retry_now]") {
    log::Capture capture;
    auto shared = std::make_shared<ScriptedPtu::Shared>();
    shared->refuse_opens = 1;
    DriverOptions o = Harness::fast_options();
    // Longer than every run limit below: only retry_now() can end this wait.
    o.backoff_initial = 120s;
    o.backoff_max = 120s;
    Harness h(o, shared);

    CHECK_FALSE(h.driver->retry_now());  // not started
    CHECK(h.driver->status().state == State::absent);
    h.driver->start();
    CHECK_FALSE(h.driver->retry_now());  // opening: never a second open
    REQUIRE(h.run_until([&] { return h.driver->status().state == State::backoff; }));
    CHECK(h.driver->status().counters.open_failures == 1);
    h.run_until([] { return false; }, 300ms);
    CHECK(h.driver->status().state == State::backoff);  // the wait is real
    CHECK(shared->opens == 0);

    REQUIRE(h.driver->retry_now());
    CHECK_FALSE(h.driver->retry_now());
    REQUIRE(h.run_until([&] { return h.driver->status().state == State::ready; }));
    CHECK(shared->opens == 1);
    CHECK(h.driver->status().counters.open_failures == 1);
    CHECK(h.driver->status().counters.reconnects == 1);

    SECTION("in ready it does nothing") {
        REQUIRE(h.run_until([&] { return h.driver->status().counters.polls >= 2; }));
        CHECK_FALSE(h.driver->retry_now());
        h.run_until([] { return false; }, 200ms);
        CHECK(h.driver->status().state == State::ready);
        CHECK(shared->opens == 1);
        CHECK(h.driver->status().counters.connection_losses == 0);
    }
    SECTION("after an unplug it reconnects at once") {
        h.peer->unplug();
        REQUIRE(h.run_until([&] { return h.driver->status().state == State::backoff; }));
        REQUIRE(h.driver->retry_now());
        REQUIRE(h.run_until([&] { return h.driver->status().state == State::ready; }));
        CHECK(shared->opens == 2);
        CHECK(h.driver->status().counters.reconnects == 2);
    }
    SECTION("after stop it does nothing") {
        h.driver->stop();
        CHECK_FALSE(h.driver->retry_now());
        CHECK(h.driver->status().state == State::absent);
        CHECK(shared->opens == 1);
    }
}

TEST_CASE("a unit's garbage reaches the log escaped: no control byte gets into the journal", "[ptu_driver]") {
    log::Capture capture;
    Harness h;
    REQUIRE(h.start_ready());
    // A terminal escape (clear screen), a BEL, a NUL and a high byte between two replies.
    h.peer->inject(std::string("\x1b[2J\x07\0\xff\r\n", 9));
    REQUIRE(h.run_until([&] { return h.driver->status().counters.decode_errors >= 1; }));
    const auto polls = h.driver->status().counters.polls;
    REQUIRE(h.run_until([&] { return h.driver->status().counters.polls >= polls + 3; }));
    std::size_t garbage_lines = 0;
    for (const log::Record& r : capture.records()) {
        INFO(r.message);
        CHECK(std::none_of(r.message.begin(), r.message.end(),
                           [](char c) { return static_cast<unsigned char>(c) < 0x20 || static_cast<unsigned char>(c) >= 0x7f; }));
        if (r.message.find("garbage: '\\x1b") != std::string::npos) ++garbage_lines;
    }
    CHECK(garbage_lines == 1);
    CHECK(h.driver->status().state == State::ready);
}
