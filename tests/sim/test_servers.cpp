// The pty and TCP transports end to end, with plain POSIX clients.
#include "posix_client.hpp"
#include "sim_test_util.hpp"

#include "r2d/scip/decoder.hpp"
#include "r2d/sim/server.hpp"

#include <boost/asio/post.hpp>
#include <nlohmann/json.hpp>

#include <fstream>
#include <thread>

using namespace r2d::sim;
using namespace r2d::sim::test;

namespace {

struct RunningSim {
    RunningSim(bool tcp, bool pty, const TempDir& dir)
        : device(exact_config(), default_scene(), std::make_shared<StaticPose>(level_pose())) {
        ServerOptions o;
        if (tcp) {
            o.tcp_host = "127.0.0.1";
            o.tcp_port = 0;
        }
        if (pty) o.pty_link = dir.file("utm30lx");
        o.control_path = dir.file("control.sock");
        o.truth_path = dir.file("truth.jsonl");
        link = dir.file("utm30lx");
        control_path = *o.control_path;
        truth_path = *o.truth_path;
        server = std::make_unique<SimServer>(io, device, o);
        port = server->tcp_port();
        thread = std::thread([this] { io.run(); });
    }
    ~RunningSim() {
        boost::asio::post(io, [this] { server->stop(); });
        io.stop();
        thread.join();
    }
    boost::asio::io_context io;
    Utm30lxDevice device;
    std::unique_ptr<SimServer> server;
    std::thread thread;
    std::uint16_t port = 0;
    std::string link, control_path, truth_path;
};

}  // namespace

TEST_CASE("TCP: one write per reply, one client at a time, reconnect after disconnect", "[sim][server][tcp]") {
    TempDir dir;
    RunningSim sim(true, false, dir);
    REQUIRE(sim.port != 0);
    Fd a(tcp_connect(sim.port));
    REQUIRE(a.fd >= 0);
    write_all(a.fd, "TM0\n");
    CHECK(read_until(a.fd, "\n\n") == "TM0\n00P\n\n");
    write_all(a.fd, "TM1\n");
    const ReadResult tm1 = read_once(a.fd, 5000, 16);
    REQUIRE(tm1.bytes.size() == 15);  // the whole reply in a single read
    CHECK(tm1.bytes.substr(0, 8) == "TM1\n00P\n");
    write_all(a.fd, "TM2\n");
    CHECK(read_until(a.fd, "\n\n") == "TM2\n00P\n\n");

    // A second client is closed at once.
    Fd b(tcp_connect(sim.port));
    REQUIRE(b.fd >= 0);
    const ReadResult refused = read_once(b.fd, 5000);
    CHECK(refused.eof);

    // Streaming, then disconnect: the sensor returns to idle and accepts again.
    write_all(a.fd, "MD0000108001000\n");
    CHECK(read_until(a.fd, "\n99b\n").find("MD0000108001000\n00P\n\n") == 0);
    a.reset();
    Fd c;
    REQUIRE(eventually([&] {
        c.reset(tcp_connect(sim.port));
        if (c.fd < 0) return false;
        write_all(c.fd, "II\n");
        const std::string ii = read_until(c.fd, "\n\n", 1000);
        return ii.rfind("II\n00P\n", 0) == 0 && ii.find("LASR:OFF") != std::string::npos;
    }));
    const auto stats = nlohmann::json::parse(control(sim.control_path, "stats").substr(3));
    CHECK(stats["clients"] == 1);
    CHECK(stats["clients_refused"] >= 1);
}

TEST_CASE("TCP: unplug drops the client, the sensor comes back", "[sim][server][tcp]") {
    TempDir dir;
    RunningSim sim(true, false, dir);
    Fd a(tcp_connect(sim.port));
    write_all(a.fd, "BM\n");
    CHECK(read_until(a.fd, "\n\n") == "BM\n00P\n\n");
    CHECK(control(sim.control_path, "unplug 400") == "ok");
    CHECK(read_until(a.fd, "never", 5000).empty());  // EOF
    Fd during(tcp_connect(sim.port));
    if (during.fd >= 0) CHECK(read_once(during.fd, 5000).eof);
    Fd back;
    REQUIRE(eventually([&] {
        back.reset(tcp_connect(sim.port));
        if (back.fd < 0) return false;
        write_all(back.fd, "II\n");
        return read_until(back.fd, "\n\n", 1000).find("LASR:OFF") != std::string::npos;
    }));
    CHECK(nlohmann::json::parse(control(sim.control_path, "stats").substr(3))["unplugs"] == 1);
}

TEST_CASE("pty: raw link, one write per reply, unplug gives EOF/EIO and the link returns", "[sim][server][pty]") {
    TempDir dir;
    RunningSim sim(false, true, dir);
    REQUIRE(exists(sim.link));
    Fd tty(open_tty(sim.link));
    REQUIRE(tty.fd >= 0);
    write_all(tty.fd, "TM0\r\n");
    CHECK(read_until(tty.fd, "\n\n") == "TM0\n00P\n\n");
    write_all(tty.fd, "TM1\n");
    const ReadResult tm1 = read_once(tty.fd, 5000, 64);
    CHECK(tm1.bytes.size() == 15);
    write_all(tty.fd, "TM2\nMD0000108001002\n");
    const std::string streamed = read_until(tty.fd, "MD0000108001000\n99b\n");
    CHECK(streamed.find("MD0000108001001\n99b\n") != std::string::npos);

    CHECK(control(sim.control_path, "unplug 500") == "ok");
    // The client sees the hang-up: read() returns 0 or fails with EIO.
    bool hung_up = false;
    for (int i = 0; i < 50 && !hung_up; ++i) {
        const ReadResult r = read_once(tty.fd, 100);
        hung_up = r.eof;
    }
    CHECK(hung_up);
    CHECK(::write(tty.fd, "VV\n", 3) < 0);
    CHECK(eventually([&] { return !exists(sim.link); }, 2000));
    REQUIRE(eventually([&] { return exists(sim.link); }, 5000));
    Fd again(open_tty(sim.link));
    REQUIRE(again.fd >= 0);
    write_all(again.fd, "BM\n");
    CHECK(read_until(again.fd, "\n\n") == "BM\n00P\n\n");
}

TEST_CASE("truth file: one JSON line per scan block written, matching the bytes", "[sim][server][truth]") {
    TempDir dir;
    RunningSim sim(true, false, dir);
    Fd a(tcp_connect(sim.port));
    write_all(a.fd, "ME0000108001003\n");
    const std::string bytes = read_until(a.fd, "ME0000108001000\n99b\n");
    std::string rest = read_until(a.fd, "\n\n", 2000);
    struct Sink {
        std::vector<r2d::scip::Reply> replies;
        void on_reply(const r2d::scip::Reply& r) { replies.push_back(r); }
        void on_error(const r2d::scip::DecodeError&) { FAIL("decode error"); }
    } sink;
    r2d::scip::Decoder dec;
    dec.feed_all(bytes + rest, sink);
    REQUIRE(sink.replies.size() == 4);
    std::vector<nlohmann::json> lines;
    REQUIRE(eventually([&] {
        std::ifstream in(sim.truth_path);
        lines.clear();
        for (std::string l; std::getline(in, l);) lines.push_back(nlohmann::json::parse(l));
        return lines.size() == 3;
    }));
    for (int i = 0; i < 3; ++i) {
        const auto& j = lines[static_cast<std::size_t>(i)];
        const auto& r = sink.replies[static_cast<std::size_t>(i + 1)];
        CHECK(j["seq"] == i);
        CHECK(j["command"] == "ME");
        CHECK(j["start"] == 0);
        CHECK(j["end"] == 1080);
        CHECK(j["cluster"] == 1);
        CHECK(j["timestamp_ms"] == r.timestamp_ms);
        CHECK(j["ranges_mm"].get<std::vector<std::uint32_t>>() == r.ranges_mm);
        CHECK(j["intensities"].get<std::vector<std::uint32_t>>() == r.intensities);
        CHECK(j["truth_range_m"].size() == 1081);
        CHECK(j["corrupted"] == false);
        CHECK(j["emit_ns"].get<std::int64_t>() > 0);
        // Noise-free config: the sent range is the rounded truth.
        CHECK(j["ranges_mm"][540] == std::llround(j["truth_range_m"][540].get<double>() * 1000));
    }
}

TEST_CASE("a host that does not run r2dsim shows in stats as late wake-ups, with when and how late", "[sim][server][tcp]") {
    const auto monotonic_ns = [] {
        return std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::steady_clock::now().time_since_epoch()).count();
    };
    TempDir dir;
    RunningSim sim(true, false, dir);
    Fd a(tcp_connect(sim.port));
    REQUIRE(a.fd >= 0);
    write_all(a.fd, "MD0000108001000\n");  // streaming: a timer wake-up every scan
    CHECK(read_until(a.fd, "\n99b\n").find("MD0000108001000\n00P\n\n") == 0);
    const auto before = nlohmann::json::parse(control(sim.control_path, "stats").substr(3));
    REQUIRE(before.contains("late_wakeups"));
    REQUIRE(before["late_recent"].is_array());
    // Block the simulator's only thread for 300 ms, as a loaded host would. (A loaded test
    // machine may add late wake-ups of its own: the one blocked is looked for among them.)
    const std::int64_t blocked_at = monotonic_ns();
    boost::asio::post(sim.io, [] { std::this_thread::sleep_for(std::chrono::milliseconds(300)); });
    std::this_thread::sleep_for(std::chrono::milliseconds(500));
    const auto after = nlohmann::json::parse(control(sim.control_path, "stats").substr(3));
    INFO(after.dump());
    CHECK(after["late_wakeups"].get<std::uint64_t>() >= before["late_wakeups"].get<std::uint64_t>() + 1);
    CHECK(after["late_max_ms"].get<double>() >= 240.0);
    bool found = false;
    for (const auto& e : after["late_recent"]) {
        const std::int64_t at = e[0].get<std::int64_t>();
        const double late_ms = e[1].get<double>();
        if (at >= blocked_at + 240'000'000 && at <= blocked_at + 500'000'000 && late_ms >= 240.0 && late_ms <= 400.0) found = true;
    }
    CHECK(found);
}
