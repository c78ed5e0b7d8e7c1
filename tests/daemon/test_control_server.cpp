// The control server in-process on a temporary socket, through the blocking client library, with
// a scripted backend: every class and every error (docs/protocol.md), the per-client bounded
// queue (a stalled client loses whole oldest frames, counted and reported, while a reader loses
// nothing), 32 clients at once, the client limit, clients that vanish mid-line or mid-frame, and
// random lines, after each of which the connection count must return to zero. Half-sweep-sized
// frames (encoded chunk by chunk while written): byte-exact for several field selections, dropped
// whole when stalled, the byte bound, and which kinds pass which in a client's queue.
// The issue's 30 s stalled-client acceptance run is in test_r2dctl.cpp, with r2dctl record as the
// recorder.
#include "control_test_util.hpp"

#include <catch2/catch.hpp>

#include <sys/socket.h>

#include <atomic>
#include <optional>
#include <random>
#include <set>

using namespace std::chrono_literals;
using r2d::client::ClientError;
using r2d::client::Connection;
using r2d::client::Message;
using r2d::daemon::CloudKind;
using r2d::daemon::ControlServerOptions;
using r2d::test::make_frame;
using r2d::test::ask_raw;
using r2d::test::kReadLimit;
using r2d::test::ServerFixture;
using nlohmann::json;

namespace {


Message ask(Connection& c, const json& request) {
    c.send(request);
    return c.read(kReadLimit);
}

/// Checks an ERROR naming `field` (and the request class, when given).
void check_error(const Message& m, const std::string& field, const std::string& request_class = "") {
    INFO(m.json.dump());
    REQUIRE(m.cls == "ERROR");
    CHECK(m.json.value("field", std::string()) == field);
    CHECK(m.json.value("request", std::string()) == request_class);
    CHECK_FALSE(m.json.value("reason", std::string()).empty());
    CHECK_FALSE(m.json.value("message", std::string()).empty());
}

/// Reads messages until a CLOUD arrives (skipping the other classes).
Message next_cloud(Connection& c) {
    for (;;) {
        Message m = c.read(kReadLimit);
        if (m.cls == "CLOUD") return m;
    }
}

void check_points_equal(const std::vector<r2d::client::Point>& got, const r2d::daemon::CloudFrame& frame) {
    REQUIRE(got.size() == frame.points.size());
    for (std::size_t i = 0; i < got.size(); ++i) {
        const auto& a = got[i];
        const auto& b = frame.points[i];
        // Bit-exact: the payload is the float32 values, not a text rendering.
        REQUIRE(a.x_m == b.x_m);
        REQUIRE(a.y_m == b.y_m);
        REQUIRE(a.z_m == b.z_m);
        REQUIRE(a.intensity == b.intensity);
        REQUIRE(a.t_s == b.t_s);
        REQUIRE(a.scan == b.scan);
        REQUIRE(a.beam == b.beam);
    }
}

}  // namespace

TEST_CASE("VERSION is sent on connect and on request", "[control]") {
    ServerFixture f;
    Connection c = f.connect();
    CHECK(c.version()["class"] == "VERSION");
    CHECK(c.version()["proto_major"] == r2d::client::proto_major);
    CHECK(c.version()["proto_minor"] == r2d::client::proto_minor);
    CHECK(c.version()["release"] == "test-1.2.3");
    const Message m = c.request(r2d::client::VersionRequest{});
    CHECK(m.cls == "VERSION");
    CHECK(m.json["proto_major"] == 1);
    CHECK(m.json.contains("id"));
}

TEST_CASE("DEVICES, STATUS and CONFIG answer with the backend's objects", "[control]") {
    ServerFixture f;
    Connection c = f.connect();
    const Message devices = c.request(r2d::client::DevicesRequest{});
    REQUIRE(devices.cls == "DEVICES");
    REQUIRE(devices.json["devices"].size() == 2);
    CHECK(devices.json["devices"][0]["model"] == "UTM-30LX");
    CHECK(devices.json["devices"][1]["state"] == "absent");

    const Message status = c.request(r2d::client::StatusRequest{});
    REQUIRE(status.cls == "STATUS");
    CHECK(status.json["mode"] == "idle");
    CHECK(status.json["client"]["dropped_frames"] == 0);
    CHECK(status.json["client"]["watch"]["scans"] == false);
    CHECK(status.json["server"]["clients"] == 1);

    const Message config = c.request(r2d::client::ConfigRequest{});
    REQUIRE(config.cls == "CONFIG");
    CHECK(config.json["config"]["pan"]["speed_deg_s"] == 20.0);

    // The id is echoed whatever its type.
    const Message with_string_id = ask(c, {{"class", "STATUS"}, {"id", "abc"}});
    CHECK(with_string_id.json["id"] == "abc");
}

TEST_CASE("MODE, CALIBRATE and PTU reach the backend validated, and its refusals become ERRORs", "[control]") {
    ServerFixture f;
    Connection c = f.connect();

    Message m = ask(c, {{"class", "MODE"}, {"mode", "capture"}, {"speed_deg_s", 20}, {"id", 7}});
    REQUIRE(m.cls == "MODE");
    CHECK(m.json["mode"] == "capture");
    CHECK(m.json["speed_deg_s"] == 20.0);
    CHECK(m.json["id"] == 7);
    m = ask(c, {{"class", "MODE"}, {"speed_deg_s", 80.5}});
    check_error(m, "speed_deg_s", "MODE");  // the device's limit, from the backend
    CHECK(m.json["reason"] == "above the PTU's 50 deg/s");

    m = ask(c, {{"class", "CALIBRATE"}, {"action", "start"}, {"sweeps", 3}});
    REQUIRE(m.cls == "CALIBRATE");
    CHECK(m.json["state"] == "started");
    CHECK(m.json["sweeps"] == 3);
    check_error(ask(c, {{"class", "CALIBRATE"}, {"action", "start"}}), "action", "CALIBRATE");
    CHECK(ask(c, {{"class", "CALIBRATE"}, {"action", "query"}}).json["state"] == "running");
    CHECK(ask(c, {{"class", "CALIBRATE"}, {"action", "cancel"}}).json["state"] == "cancelled");

    m = ask(c, {{"class", "PTU"}, {"action", "goto"}, {"pan_deg", -90.5}, {"tilt_deg", 10}});
    REQUIRE(m.cls == "PTU");
    CHECK(m.json["pan_deg"] == -90.5);
    check_error(ask(c, {{"class", "PTU"}, {"action", "goto"}, {"tilt_deg", -60}}), "tilt_deg", "PTU");
    CHECK(ask(c, {{"class", "PTU"}, {"action", "halt"}}).json["action"] == "halt");

    const auto [modes, calibrations, ptus] = f.on_io([&] {
        return std::tuple{f.backend.modes, f.backend.calibrations, f.backend.ptu_requests};
    });
    REQUIRE(modes.size() == 2);
    CHECK(modes[0].mode == r2d::client::Mode::capture);
    CHECK(modes[0].speed_deg_s == 20.0);
    CHECK_FALSE(modes[1].mode.has_value());
    REQUIRE(calibrations.size() == 4);
    CHECK(calibrations[0].sweeps == 3);
    REQUIRE(ptus.size() == 3);
    CHECK(ptus[0].action == r2d::client::PtuAction::go_to);
    CHECK(ptus[0].pan_deg == -90.5);
    CHECK(ptus[0].tilt_deg == 10.0);
    CHECK(ptus[2].action == r2d::client::PtuAction::halt);
}

TEST_CASE("every bad request gets an ERROR naming the field, and the connection stays open", "[control][errors]") {
    ServerFixture f;
    Connection c = f.connect();

    struct Case {
        std::string line;
        std::string field;
        std::string request;
    };
    const std::vector<Case> cases = {
        {R"({"class":"STATUS")", "", ""},                      // truncated JSON
        {R"(not json at all)", "", ""},
        {R"([1,2,3])", "", ""},                                // not an object
        {R"("STATUS")", "", ""},
        {R"({})", "class", ""},
        {R"({"class":42})", "class", ""},
        {R"({"class":"FLY"})", "class", ""},
        {R"({"class":"status"})", "class", ""},                // classes are upper case
        {R"({"class":"STATUS","id":{"a":1}})", "id", ""},
        {R"({"class":"STATUS","id":1.5})", "id", ""},
        {R"({"class":"VERSION","verbose":true})", "verbose", "VERSION"},
        {R"({"class":"DEVICES","all":1})", "all", "DEVICES"},
        {R"({"class":"STATUS","x":null})", "x", "STATUS"},
        {R"({"class":"CONFIG","section":"pan"})", "section", "CONFIG"},
        {R"({"class":"WATCH","enable":"yes"})", "enable", "WATCH"},
        {R"({"class":"WATCH","scans":1})", "scans", "WATCH"},
        {R"({"class":"WATCH","sweeps":null})", "sweeps", "WATCH"},
        {R"({"class":"WATCH","status":"true"})", "status", "WATCH"},
        {R"({"class":"WATCH","events":[]})", "events", "WATCH"},
        {R"({"class":"WATCH","fields":"x"})", "fields", "WATCH"},
        {R"({"class":"WATCH","fields":[]})", "fields", "WATCH"},
        {R"({"class":"WATCH","fields":["x","rgb"]})", "fields", "WATCH"},
        {R"({"class":"WATCH","fields":["x","x"]})", "fields", "WATCH"},
        {R"({"class":"WATCH","fields":[1]})", "fields", "WATCH"},
        {R"({"class":"WATCH","scan":true})", "scan", "WATCH"},  // misspelt key
        {R"({"class":"MODE"})", "mode", "MODE"},
        {R"({"class":"MODE","mode":"fly"})", "mode", "MODE"},
        {R"({"class":"MODE","mode":1})", "mode", "MODE"},
        {R"({"class":"MODE","speed_deg_s":0})", "speed_deg_s", "MODE"},
        {R"({"class":"MODE","speed_deg_s":-5})", "speed_deg_s", "MODE"},
        {R"({"class":"MODE","speed_deg_s":101})", "speed_deg_s", "MODE"},
        {R"({"class":"MODE","speed_deg_s":1e999})", "", ""},   // not a double: malformed JSON
        {R"({"class":"MODE","speed_deg_s":"20"})", "speed_deg_s", "MODE"},
        {R"({"class":"MODE","mode":"idle","rate":2})", "rate", "MODE"},
        {R"({"class":"CALIBRATE"})", "action", "CALIBRATE"},
        {R"({"class":"CALIBRATE","action":"begin"})", "action", "CALIBRATE"},
        {R"({"class":"CALIBRATE","action":"start","sweeps":0})", "sweeps", "CALIBRATE"},
        {R"({"class":"CALIBRATE","action":"start","sweeps":101})", "sweeps", "CALIBRATE"},
        {R"({"class":"CALIBRATE","action":"start","sweeps":2.5})", "sweeps", "CALIBRATE"},
        {R"({"class":"CALIBRATE","action":"start","sweeps":18446744073709551615})", "sweeps", "CALIBRATE"},
        {R"({"class":"CALIBRATE","action":"query","sweeps":2})", "sweeps", "CALIBRATE"},
        {R"({"class":"CALIBRATE","action":"start","pipeline":"x"})", "pipeline", "CALIBRATE"},
        {R"({"class":"PTU"})", "action", "PTU"},
        {R"({"class":"PTU","action":"goto"})", "pan_deg", "PTU"},
        {R"({"class":"PTU","action":"goto","pan_deg":181})", "pan_deg", "PTU"},
        {R"({"class":"PTU","action":"goto","pan_deg":"north"})", "pan_deg", "PTU"},
        {R"({"class":"PTU","action":"goto","tilt_deg":-91})", "tilt_deg", "PTU"},
        {R"({"class":"PTU","action":"goto","pan_deg":0,"speed_deg_s":0})", "speed_deg_s", "PTU"},
        {R"({"class":"PTU","action":"halt","pan_deg":0})", "pan_deg", "PTU"},
        {R"({"class":"PTU","action":"spin"})", "action", "PTU"},
    };
    for (const Case& k : cases) {
        INFO(k.line);
        check_error(ask_raw(c, k.line), k.field, k.request);
    }
    // None of them reached the backend.
    CHECK(f.on_io([&] { return f.backend.modes.size() + f.backend.calibrations.size() + f.backend.ptu_requests.size(); }) == 0);

    // An error keeps the request's id when the id itself was valid.
    const Message with_id = ask_raw(c, R"({"class":"MODE","mode":"fly","id":"m1"})");
    CHECK(with_id.json["id"] == "m1");

    // Binary garbage: NUL bytes, invalid UTF-8, control characters.
    const std::string garbage("\x00\xff\xfe{\x01\"class\":\xc3\x28}", 16);
    check_error(ask_raw(c, garbage), "");
    // Invalid UTF-8 inside a JSON string.
    check_error(ask_raw(c, std::string("{\"class\":\"\xc3\x28\"}")), "");

    // Blank lines are not requests: no answer; the next request is answered.
    c.send_raw("\n   \r\n\t\n");
    CHECK(c.request(r2d::client::StatusRequest{}).cls == "STATUS");

    // CRLF line ends are accepted.
    CHECK(ask_raw(c, "{\"class\":\"VERSION\"}\r").cls == "VERSION");

    // Still the same connection, and the ERRORs were counted.
    const auto s = f.stats();
    CHECK(s.clients == 1);
    CHECK(s.clients_accepted == 1);
    CHECK(s.errors == cases.size() + 3);
}

TEST_CASE("a request line over the cap gets one ERROR, its rest is discarded, the connection stays", "[control][errors]") {
    ControlServerOptions options;
    options.max_request_bytes = 256;
    ServerFixture f(options);
    Connection c = f.connect();

    // Exactly at the cap: accepted (padding inside the JSON with spaces).
    std::string at_cap = R"({"class":"VERSION")";
    at_cap += std::string(256 - at_cap.size() - 1, ' ') + "}";
    REQUIRE(at_cap.size() == 256);
    CHECK(ask_raw(c, at_cap).cls == "VERSION");

    // One byte over (with a CR allowed before the newline, 258 bytes are the first sure to be too
    // long): refused. Sent in pieces, the ERROR comes once, before the line ends.
    const std::string over = at_cap + "  ";
    c.send_raw(over.substr(0, 100));
    c.send_raw(over.substr(100));
    const Message e = c.read(kReadLimit);
    check_error(e, "");
    CHECK(e.json["reason"].get<std::string>().find("256") != std::string::npos);
    c.send_raw(R"({"class":"VERSION"})" + std::string(300, 'x'));  // still the same line: discarded
    c.send_raw("\n");
    // A line of exactly 257 bytes: too long too (the ERROR comes with its newline).
    check_error(ask_raw(c, at_cap + " "), "");

    // A huge line (1 MB, no JSON in sight) gets one ERROR and does not grow the server's memory.
    c.send_raw(std::string(1 << 20, 'a') + "\n");
    check_error(c.read(kReadLimit), "");
    // The next line is an ordinary request again.
    const Message after = c.request(r2d::client::StatusRequest{});
    CHECK(after.cls == "STATUS");
    CHECK(f.stats().errors == 3);
}

TEST_CASE("the backend throwing is an ERROR, not a crash", "[control][errors]") {
    ServerFixture f;
    f.on_io([&] { f.backend.throw_from_status = true; });
    Connection c = f.connect();
    const Message m = c.request(r2d::client::StatusRequest{});
    check_error(m, "", "STATUS");
    CHECK(m.json["reason"].get<std::string>().find("status exploded") != std::string::npos);
    f.on_io([&] { f.backend.throw_from_status = false; });
    CHECK(c.request(r2d::client::StatusRequest{}).cls == "STATUS");
}

TEST_CASE("WATCH selects clouds by kind and by field, and payloads decode to the published points", "[control][watch]") {
    ServerFixture f;
    Connection all = f.connect();
    Connection xyz_sweeps = f.connect();
    Connection nothing = f.connect();

    Message w = ask(all, {{"class", "WATCH"}, {"scans", true}, {"sweeps", true}});
    REQUIRE(w.cls == "WATCH");
    CHECK(w.json["scans"] == true);
    CHECK(w.json["status"] == false);
    CHECK(w.json["fields"] == json::array({"x", "y", "z", "intensity", "t", "scan", "beam"}));
    w = ask(xyz_sweeps, {{"class", "WATCH"}, {"sweeps", true}, {"fields", {"beam", "z", "x", "y"}}});
    CHECK(w.json["fields"] == json::array({"x", "y", "z", "beam"}));  // canonical order
    w = ask(nothing, {{"class", "WATCH"}, {"enable", false}, {"scans", true}});
    CHECK(w.json["scans"] == false);

    const auto scan = make_frame(CloudKind::scan, 41, 1081);
    auto sweep_frame = std::make_shared<r2d::daemon::CloudFrame>(*make_frame(CloudKind::half_sweep, 1080, 5000));
    sweep_frame->complete = false;
    sweep_frame->incomplete_reason = "3 scans lost";
    const r2d::daemon::CloudFramePtr sweep = sweep_frame;
    f.on_io([&] {
        f.server().publish_cloud(scan);
        f.server().publish_cloud(sweep);
    });

    Message m = next_cloud(all);
    const auto& h = m.cloud->header;
    CHECK(h.kind == r2d::client::CloudKind::scan);
    CHECK(h.frame == "r2d_pan");
    CHECK(h.count == 1081);
    CHECK(h.layout.point_step == 28);
    CHECK(h.bytes == 1081 * 28);
    CHECK(h.stamp_ns == scan->stamp_ns);
    CHECK(h.stamp_unix_ns == scan->stamp_unix_ns);
    CHECK(h.received_ns == std::optional<std::int64_t>(scan->received_ns));
    CHECK(h.first_scan == 41);
    CHECK(h.calibration_version == 3);
    CHECK(h.complete);
    CHECK(h.dropped == 0);
    CHECK(m.json["height"] == 1);
    CHECK(m.json["is_bigendian"] == false);
    CHECK(h.layout == r2d::client::PointLayout::for_fields(r2d::client::FieldSet::all()));
    check_points_equal(m.cloud->points(), *scan);

    m = next_cloud(all);
    CHECK(m.cloud->header.kind == r2d::client::CloudKind::sweep);
    CHECK(m.cloud->header.sweep_id == sweep->sweep_id);
    CHECK(m.cloud->header.half == r2d::client::SweepHalf::followed);
    CHECK_FALSE(m.cloud->header.complete);
    CHECK(m.cloud->header.incomplete_reason == "3 scans lost");
    CHECK_FALSE(m.cloud->header.received_ns.has_value());  // scan frames only
    CHECK_FALSE(m.json.contains("received_ns"));
    check_points_equal(m.cloud->points(), *sweep);

    // The sweep watcher gets only the sweep, with x, y, z and beam: 3 floats and a uint16, 16 bytes.
    m = next_cloud(xyz_sweeps);
    CHECK(m.cloud->header.kind == r2d::client::CloudKind::sweep);
    CHECK(m.cloud->header.layout.point_step == 16);
    REQUIRE(m.cloud->header.layout.fields.size() == 4);
    CHECK(m.cloud->header.layout.fields[3].name == "beam");
    CHECK(m.cloud->header.layout.fields[3].offset == 12);
    CHECK(m.cloud->payload.size() == 5000 * 16);
    const auto pts = m.cloud->points();
    REQUIRE(pts.size() == 5000);
    for (std::size_t i = 0; i < pts.size(); i += 97) {
        CHECK(pts[i].x_m == sweep->points[i].x_m);
        CHECK(pts[i].beam == sweep->points[i].beam);
        CHECK(pts[i].intensity == 0.0F);  // not carried
    }

    // The one watching nothing gets nothing: its next message is the answer to a request.
    // (A cloud for it would have been queued before this answer, since the frames were published
    // before the request was sent: request() would have kept it for read().)
    CHECK(nothing.request(r2d::client::StatusRequest{}).cls == "STATUS");
    CHECK_THROWS_AS(nothing.read(1ms), ClientError);
}

TEST_CASE("pushed STATUS and events reach only the clients that watch them", "[control][watch]") {
    ServerFixture f;
    Connection status_watcher = f.connect();
    Connection event_watcher = f.connect();
    ask(status_watcher, {{"class", "WATCH"}, {"status", true}});
    ask(event_watcher, {{"class", "WATCH"}, {"events", true}});

    f.on_io([&] {
        f.server().publish_event(json{{"state", "no class"}});  // refused: not sent to anyone
        f.server().publish_status({{"mode", "capture"}, {"lidar", "streaming"}});
        f.server().publish_event({{"class", "CALIBRATE"}, {"state", "progress"}, {"fraction", 0.25}});
    });
    Message m = status_watcher.read(kReadLimit);
    CHECK(m.cls == "STATUS");
    CHECK(m.json["mode"] == "capture");
    m = event_watcher.read(kReadLimit);
    CHECK(m.cls == "CALIBRATE");
    CHECK(m.json["fraction"] == 0.25);
    // Nothing else is queued for either: their next message answers a request.
    CHECK(status_watcher.request(r2d::client::VersionRequest{}).cls == "VERSION");
    CHECK(event_watcher.request(r2d::client::VersionRequest{}).cls == "VERSION");
    CHECK_THROWS_AS(status_watcher.read(1ms), ClientError);
    CHECK_THROWS_AS(event_watcher.read(1ms), ClientError);
}

TEST_CASE("a stalled client drops whole oldest frames, counted and reported, while a reader loses nothing", "[control][queue]") {
    ControlServerOptions options;
    options.max_queued_frames = 4;
    options.max_queued_messages = 8;
    ServerFixture f(options);
    Connection reader = f.connect();
    Connection stalled = f.connect();
    ask(reader, {{"class", "WATCH"}, {"scans", true}});
    ask(stalled, {{"class", "WATCH"}, {"scans", true}, {"status", true}});
    // A small receive buffer on the stalled side, so that its queue fills after a few frames.
    const int small = 16 * 1024;
    ::setsockopt(stalled.fd(), SOL_SOCKET, SO_RCVBUF, &small, sizeof small);

    constexpr std::uint64_t kFrames = 300;
    constexpr std::size_t kPoints = 1081;
    std::atomic<std::uint64_t> received{0};
    std::vector<std::uint64_t> reader_seqs;
    std::uint64_t reader_max_dropped = 0;
    std::thread reading([&] {
        while (received < kFrames) {
            Message m = next_cloud(reader);
            reader_seqs.push_back(m.cloud->header.first_scan);
            reader_max_dropped = std::max(reader_max_dropped, m.cloud->header.dropped);
            const auto pts = m.cloud->points();
            if (pts.size() != kPoints || pts.back().scan != m.cloud->header.first_scan) break;
            ++received;
        }
    });
    // Paced by the reader (never more than 2 frames ahead of it), so the reader's own queue of 4
    // can never overflow however slow the machine: any loss would be the server's fault.
    for (std::uint64_t seq = 1; seq <= kFrames; ++seq) {
        while (seq > received + 2) std::this_thread::sleep_for(100us);
        f.on_io([&] {
            f.server().publish_cloud(make_frame(CloudKind::scan, seq, kPoints));
            f.server().publish_status({{"seq", seq}});
        });
    }
    reading.join();
    REQUIRE(reader_seqs.size() == kFrames);
    for (std::uint64_t i = 0; i < kFrames; ++i) REQUIRE(reader_seqs[i] == i + 1);
    CHECK(reader_max_dropped == 0);

    const auto during = f.stats();
    CHECK(during.frames_published == kFrames);
    CHECK(during.frames_dropped > 0);
    CHECK(during.messages_dropped > 0);

    // The stalled client wakes up: everything it gets is in order, whole, and what it missed is
    // exactly what the server reports.
    std::uint64_t got = 0;
    std::uint64_t last_seq = 0;
    std::uint64_t reported_frames = 0;
    std::uint64_t reported_messages = 0;
    std::uint64_t last_header_dropped = 0;
    std::uint64_t statuses = 0;
    bool gap_reported = true;
    while (last_seq < kFrames) {
        Message m = stalled.read(kReadLimit);
        if (m.cls == "DROPPED") {
            reported_frames += m.json["frames"].get<std::uint64_t>();
            reported_messages += m.json["messages"].get<std::uint64_t>();
            CHECK(m.json["total_frames"] == reported_frames);
            gap_reported = true;
        } else if (m.cls == "STATUS") {
            ++statuses;
        } else if (m.cls == "CLOUD") {
            const std::uint64_t seq = m.cloud->header.first_scan;
            REQUIRE(seq > last_seq);
            if (seq != last_seq + 1) {
                // A gap is announced by a DROPPED before the frame after it.
                CHECK(gap_reported);
            }
            gap_reported = false;
            last_seq = seq;
            ++got;
            last_header_dropped = m.cloud->header.dropped;
            REQUIRE(m.cloud->points().size() == kPoints);
        }
    }
    CHECK(got + reported_frames == kFrames);
    CHECK(last_header_dropped == reported_frames);
    // The last STATUS (seq kFrames, the newest, never dropped) comes after the last frame.
    for (bool last_status = false; !last_status;) {
        Message m = stalled.read(kReadLimit);
        if (m.cls == "DROPPED") {
            reported_frames += m.json["frames"].get<std::uint64_t>();
            reported_messages += m.json["messages"].get<std::uint64_t>();
        } else if (m.cls == "STATUS") {
            ++statuses;
            last_status = m.json["seq"] == kFrames;
        }
    }
    CHECK(statuses + reported_messages == kFrames);
    const Message status = stalled.request(r2d::client::StatusRequest{});
    CHECK(status.json["client"]["dropped_frames"] == reported_frames);
    CHECK(status.json["client"]["dropped_messages"] == reported_messages);
    CHECK(f.stats().frames_dropped == reported_frames);
    CHECK(f.stats().frames_queued == 2 * kFrames);  // one delivery queued per client per frame
    INFO("the stalled client received " << got << " of " << kFrames << " frames");
}

TEST_CASE("frames dropped while another is being written never corrupt the stream", "[control][queue]") {
    // A reader that keeps up only partly, and a publisher that hands over frames as fast as it
    // can: drops happen while writes are in flight. Every frame read must be whole and intact,
    // and what was read plus what was reported dropped must be what was published.
    // (The default queue of 8: with a short queue a deque happens to erase by moving the later
    // elements, which hid a bug that a longer one exposed.)
    ServerFixture f;
    Connection c = f.connect();
    ask(c, {{"class", "WATCH"}, {"scans", true}});
    constexpr std::uint64_t kFrames = 3000;
    std::thread publisher([&] {
        for (std::uint64_t seq = 1; seq <= kFrames; ++seq) {
            auto frame = make_frame(CloudKind::scan, seq, 1081);
            f.on_io([&] { f.server().publish_cloud(frame); });
        }
    });
    std::uint64_t got = 0;
    std::uint64_t reported = 0;
    std::uint64_t last_seq = 0;
    std::uint64_t bad = 0;
    std::string stream_error;
    while (last_seq < kFrames) {
        Message m;
        try {
            m = c.read(kReadLimit);
        } catch (const ClientError& e) {  // a corrupted stream: ClientError(protocol)
            stream_error = e.what();
            break;
        }
        if (m.cls == "DROPPED") reported += m.json["frames"].get<std::uint64_t>();
        if (!m.cloud) continue;
        const std::uint64_t seq = m.cloud->header.first_scan;
        const auto pts = m.cloud->points();
        if (seq <= last_seq || pts.size() != 1081 || pts[1080].scan != seq || pts[1080].x_m != static_cast<float>(seq) + 0.001F * 1080.0F ||
            m.cloud->header.dropped != reported)
            ++bad;
        last_seq = seq;
        ++got;
        // Read slower than the publisher now and then, so that the queue overflows mid-write.
        if (got % 4 == 0) std::this_thread::sleep_for(1ms);
    }
    publisher.join();
    REQUIRE(stream_error.empty());
    CHECK(bad == 0);
    CHECK(got + reported == kFrames);
    CHECK(f.stats().frames_dropped == reported);
}

TEST_CASE("32 clients at once each receive every frame", "[control][clients]") {
    ControlServerOptions options;
    options.max_queued_frames = 64;  // more than the frames published: no drop is possible
    ServerFixture f(options);
    constexpr int kClients = 32;
    constexpr std::uint64_t kFrames = 40;
    std::vector<Connection> clients;
    for (int i = 0; i < kClients; ++i) {
        clients.push_back(f.connect());
        // Half of them with fewer fields: two encodings per frame.
        json watch = {{"class", "WATCH"}, {"scans", true}};
        if (i % 2 == 1) watch["fields"] = {"x", "y", "z"};
        REQUIRE(ask(clients.back(), watch).cls == "WATCH");
    }
    CHECK(f.stats().clients == kClients);

    std::atomic<int> failures{0};
    std::vector<std::thread> readers;
    for (int i = 0; i < kClients; ++i) {
        readers.emplace_back([&, i] {
            try {
                for (std::uint64_t seq = 1; seq <= kFrames; ++seq) {
                    Message m = next_cloud(clients[static_cast<std::size_t>(i)]);
                    const auto pts = m.cloud->points();
                    const bool ok = m.cloud->header.first_scan == seq && pts.size() == 1081 && m.cloud->header.dropped == 0 &&
                                    pts[1080].x_m == static_cast<float>(seq) + 0.001F * 1080.0F &&
                                    m.cloud->header.layout.point_step == (i % 2 == 1 ? 12U : 28U);
                    if (!ok) ++failures;
                }
            } catch (const std::exception&) {
                ++failures;
            }
        });
    }
    for (std::uint64_t seq = 1; seq <= kFrames; ++seq) f.on_io([&] { f.server().publish_cloud(make_frame(CloudKind::scan, seq, 1081)); });
    for (auto& t : readers) t.join();
    CHECK(failures == 0);
    const auto s = f.stats();
    CHECK(s.frames_dropped == 0);
    CHECK(s.frames_queued == kClients * kFrames);
    clients.clear();
    CHECK(f.wait_all_closed());
}

TEST_CASE("clients over max_clients get an ERROR and are closed, and the limit frees up again", "[control][clients]") {
    ControlServerOptions options;
    options.max_clients = 3;
    ServerFixture f(options);
    std::vector<Connection> clients;
    for (int i = 0; i < 3; ++i) clients.push_back(f.connect());
    try {
        (void)f.connect();
        FAIL("the fourth client was accepted");
    } catch (const ClientError& e) {
        CHECK(e.kind() == ClientError::Kind::connect);
        CHECK(std::string(e.what()).find("too many clients") != std::string::npos);
    }
    CHECK(f.stats().clients_refused == 1);
    CHECK(f.stats().clients == 3);
    clients.erase(clients.begin());
    REQUIRE(f.wait_until([](const auto& s) { return s.clients == 2; }));
    clients.push_back(f.connect());
    CHECK(clients.back().request(r2d::client::StatusRequest{}).cls == "STATUS");
}

TEST_CASE("clients that vanish mid-line, mid-frame or after a half-close leave nothing behind", "[control][clients]") {
    ServerFixture f;
    {
        // Truncated request, then gone.
        Connection c = f.connect();
        c.send_raw(R"({"class":"STAT)");
    }
    {
        // Watching big sweeps, reads one header's worth, then gone while the server writes.
        Connection c = f.connect();
        ask(c, {{"class", "WATCH"}, {"sweeps", true}});
        f.on_io([&] {
            for (int i = 0; i < 3; ++i) f.server().publish_cloud(make_frame(CloudKind::half_sweep, 720 + i, 200'000));
        });
        char buf[512];
        (void)::recv(c.fd(), buf, sizeof buf, 0);
    }
    {
        // Requests, then a half-close: the answers still come, then the server closes.
        Connection c = f.connect();
        ask(c, {{"class", "WATCH"}, {"scans", true}});
        c.send(json{{"class", "STATUS"}, {"id", 1}});
        c.send(json{{"class", "FLY"}});
        c.shutdown_send();
        f.on_io([&] { f.server().publish_cloud(make_frame(CloudKind::scan, 1, 10)); });
        std::vector<std::string> classes;
        try {
            for (;;) {
                const Message m = c.read(kReadLimit);
                if (m.cls != "CLOUD") classes.push_back(m.cls);
            }
        } catch (const ClientError& e) {
            CHECK(e.kind() == ClientError::Kind::closed);
        }
        // The cloud published after the half-close may have been queued before the server read
        // the end of stream (the watch ends there); the answers come in order either way.
        REQUIRE(classes.size() == 2);
        CHECK(classes[0] == "STATUS");
        CHECK(classes[1] == "ERROR");
    }
    CHECK(f.wait_all_closed());
    CHECK(f.stats().clients_accepted == 3);
}

TEST_CASE("a client that sends requests without reading is paused, then answered in full", "[control][queue]") {
    for (const std::size_t max_pending : {std::size_t{1}, std::size_t{4}, std::size_t{64}}) {
        ControlServerOptions options;
        options.max_pending_replies = max_pending;
        ServerFixture f(options);
        Connection c = f.connect();
        constexpr int kRequests = 2000;  // ~70 KB of requests in one go, ~200 KB of answers
        std::string batch;
        for (int i = 0; i < kRequests; ++i) batch += json{{"class", "VERSION"}, {"id", i}}.dump() + "\n";
        std::thread sender([&] { c.send_raw(batch); });
        int answered = 0;
        for (; answered < kRequests; ++answered) {
            const Message m = c.read(kReadLimit);
            INFO("max_pending_replies " << max_pending);
            REQUIRE(m.json["id"] == answered);
        }
        sender.join();
        CHECK(answered == kRequests);
        // Paused or not, it is still served afterwards.
        CHECK(c.request(r2d::client::StatusRequest{}).cls == "STATUS");
    }
}

TEST_CASE("a frame larger than max_queued_bytes is still delivered when the queue is empty", "[control][queue]") {
    ControlServerOptions options;
    options.max_queued_bytes = 1000;
    ServerFixture f(options);
    Connection c = f.connect();
    ask(c, {{"class", "WATCH"}, {"scans", true}});
    const auto frame = make_frame(CloudKind::scan, 5, 1081);
    f.on_io([&] { f.server().publish_cloud(frame); });
    const Message m = next_cloud(c);
    check_points_equal(m.cloud->points(), *frame);
}

TEST_CASE("the optional TCP listener speaks the same protocol", "[control][tcp]") {
    // "localhost" is a valid control.tcp host (the configuration's rule): it binds 127.0.0.1.
    for (const char* host : {"127.0.0.1", "localhost"}) {
        INFO(host);
        ServerFixture f;
        const auto bound = f.on_io([&] { return f.server().listen_tcp(host, 0); });
        REQUIRE(bound);
        Connection c = Connection::connect_tcp("127.0.0.1", *bound, kReadLimit);
        CHECK(c.version()["proto_major"] == 1);
        CHECK(c.request(r2d::client::DevicesRequest{}).cls == "DEVICES");
    }
    ServerFixture f;
    const auto bad = f.on_io([&] { return f.server().listen_tcp("localhost-ish", 0); });
    REQUIRE_FALSE(bad);
    CHECK(bad.error().message.find("not an IP address") != std::string::npos);
}

TEST_CASE("random and truncated lines never stop the server, and every connection is released", "[control][fuzz]") {
    ControlServerOptions options;
    options.max_request_bytes = 512;
    ServerFixture f(options);
    std::mt19937 rng(20261216);
    const std::vector<std::string> seeds = {
        R"({"class":"WATCH","scans":true,"fields":["x","y"]})", R"({"class":"MODE","mode":"capture","speed_deg_s":20})",
        R"({"class":"PTU","action":"goto","pan_deg":10,"tilt_deg":-3})", R"({"class":"CALIBRATE","action":"start","sweeps":2})",
        R"({"class":"STATUS","id":"x"})", R"({"class":"DEVICES"})"};

    // Each line is non-blank and has no newline inside, so each must get exactly one answer.
    const auto random_line = [&]() {
        std::string line;
        switch (rng() % 4) {
        case 0: {  // random bytes
            const std::size_t n = 1 + rng() % 700;
            for (std::size_t i = 0; i < n; ++i) line.push_back(static_cast<char>(rng() % 256));
            break;
        }
        case 1: {  // a valid request with bytes flipped
            line = seeds[rng() % seeds.size()];
            for (int k = 0; k < 3; ++k) line[rng() % line.size()] = static_cast<char>(rng() % 256);
            break;
        }
        case 2: {  // a truncated valid request
            const std::string& s = seeds[rng() % seeds.size()];
            line = s.substr(0, 1 + rng() % (s.size() - 1));
            break;
        }
        default: line = seeds[rng() % seeds.size()]; break;
        }
        for (char& ch : line)
            if (ch == '\n') ch = 'n';
        line[0] = '#';  // never blank (blank lines are not answered)
        if (rng() % 2 == 0) line[0] = '{';
        return line;
    };

    for (int round = 0; round < 40; ++round) {
        Connection c = f.connect();
        const int lines = 1 + static_cast<int>(rng() % 20);
        std::string batch;
        for (int i = 0; i < lines; ++i) batch += random_line() + "\n";
        const bool vanish = rng() % 3 == 0;
        if (vanish) {
            // Half a line, then gone without reading anything.
            c.send_raw(batch + random_line().substr(0, 5));
            f.on_io([&] { f.server().publish_cloud(make_frame(CloudKind::scan, 1, 1081)); });
            continue;
        }
        c.send_raw(batch);
        f.on_io([&] { f.server().publish_cloud(make_frame(CloudKind::scan, 2, 1081)); });
        c.shutdown_send();
        int answers = 0;
        try {
            for (;;) {
                const Message m = c.read(kReadLimit);
                if (m.cls != "CLOUD" && m.cls != "DROPPED") ++answers;
            }
        } catch (const ClientError& e) {
            REQUIRE(e.kind() == ClientError::Kind::closed);
        }
        INFO("round " << round << ": " << batch);
        REQUIRE(answers == lines);
    }
    CHECK(f.wait_all_closed());
    // Still serving.
    Connection c = f.connect();
    CHECK(c.request(r2d::client::StatusRequest{}).cls == "STATUS");
    CHECK(f.stats().clients_accepted == 41);
}

// ---- large frames (half sweeps): encoded chunk by chunk while written, scans pass them ----

namespace {

/// The payload a frame must arrive as for `fields`: the whole frame encoded at once by the
/// client library's codec (the server encodes large frames chunk by chunk: they must agree).
std::vector<std::byte> whole_payload(const r2d::daemon::CloudFrame& frame, r2d::client::FieldSet fields) {
    const auto layout = r2d::client::PointLayout::for_fields(fields);
    std::vector<std::byte> out(frame.points.size() * layout.point_step);
    r2d::client::encode_points(layout, std::span<const r2d::daemon::CloudPoint>(frame.points), out.data());
    return out;
}

/// The bytes DROPPED counts for a frame: its header line without "dropped" and the closing
/// brace, and its payload.
std::uint64_t wire_bytes(const r2d::daemon::CloudFrame& frame, r2d::client::FieldSet fields) {
    const auto layout = r2d::client::PointLayout::for_fields(fields);
    const std::string line = r2d::client::dump_line(r2d::daemon::cloud_header(frame, layout).to_json_without_dropped());
    return line.size() - 1 + frame.points.size() * layout.point_step;
}

/// What a lazily encoded frame holds while it waits (the queue's byte bound): the same header
/// prefix and the daemon's own points.
std::uint64_t held_bytes(const r2d::daemon::CloudFrame& frame, r2d::client::FieldSet fields) {
    const auto layout = r2d::client::PointLayout::for_fields(fields);
    const std::string line = r2d::client::dump_line(r2d::daemon::cloud_header(frame, layout).to_json_without_dropped());
    return line.size() - 1 + frame.points.size() * sizeof(r2d::daemon::CloudPoint);
}

r2d::client::FieldSet fields_of(std::initializer_list<r2d::client::Field> list) {
    r2d::client::FieldSet s;
    for (const auto f : list) s.insert(f);
    return s;
}

json watch_sweeps(r2d::client::FieldSet fields, bool scans = false, bool events = false) {
    return {{"class", "WATCH"}, {"sweeps", true}, {"scans", scans}, {"events", events}, {"fields", fields.names()}};
}

/// Waits until the server has handled `n` requests in all (a request sent by a client that is
/// not reading cannot be confirmed by its answer).
void wait_requests(ServerFixture& f, std::uint64_t n) {
    REQUIRE(f.wait_until([n](const r2d::daemon::ControlServerStats& s) { return s.requests >= n; }));
}

}  // namespace

TEST_CASE("400k-point half sweeps arrive byte-exact for several field selections and clients, one closing mid-frame",
          "[control][large]") {
    using r2d::client::Field;
    ServerFixture f;
    const std::vector<r2d::client::FieldSet> selections = {
        r2d::client::FieldSet::all(), fields_of({Field::x, Field::y, Field::z}), fields_of({Field::beam}),
        fields_of({Field::x, Field::y, Field::z, Field::intensity, Field::t}), r2d::client::FieldSet::all()};
    std::vector<Connection> clients;
    for (const auto& s : selections) {
        clients.push_back(f.connect());
        REQUIRE(ask(clients.back(), watch_sweeps(s, true)).cls == "WATCH");
    }
    std::optional<Connection> leaver(f.connect());
    REQUIRE(ask(*leaver, watch_sweeps(r2d::client::FieldSet::all())).cls == "WATCH");

    // 400 003 points: the chunks (9362 points of 28 bytes in 256 KiB) do not divide it.
    const auto big1 = make_frame(CloudKind::half_sweep, 360, 400'003);
    const auto scan = make_frame(CloudKind::scan, 361, 1081);
    const auto big2 = make_frame(CloudKind::half_sweep, 720, 400'003);
    f.on_io([&] {
        f.server().publish_cloud(big1);
        f.server().publish_cloud(scan);
        f.server().publish_cloud(big2);
    });
    // The leaver reads part of the first frame's payload and closes; the others must not notice.
    {
        std::vector<char> part(200'000);
        std::size_t got = 0;
        while (got < part.size()) {
            const ssize_t n = ::read(leaver->fd(), part.data() + got, part.size() - got);
            REQUIRE(n > 0);
            got += static_cast<std::size_t>(n);
        }
        leaver.reset();
    }
    for (std::size_t c = 0; c < clients.size(); ++c) {
        INFO("client " << c << " fields " << json(selections[c].names()).dump());
        std::vector<Message> got;
        for (int k = 0; k < 3; ++k) got.push_back(next_cloud(clients[c]));
        // The scan was published between the two big frames: it passes big2 (not started when
        // big1 ended), never big1 (being written when it came).
        REQUIRE(got[0].cloud->header.kind == r2d::client::CloudKind::sweep);
        REQUIRE(got[1].cloud->header.kind == r2d::client::CloudKind::scan);
        REQUIRE(got[2].cloud->header.kind == r2d::client::CloudKind::sweep);
        CHECK(got[0].cloud->header.first_scan == 360);
        CHECK(got[2].cloud->header.first_scan == 720);
        CHECK(got[1].cloud->payload == whole_payload(*scan, selections[c]));
        for (const int k : {0, 2}) {
            const auto& frame = k == 0 ? *big1 : *big2;
            CHECK(got[k].cloud->header.count == frame.points.size());
            CHECK(got[k].cloud->header.layout == r2d::client::PointLayout::for_fields(selections[c]));
            CHECK(got[k].cloud->payload == whole_payload(frame, selections[c]));
            CHECK(got[k].cloud->header.dropped == 0);
        }
        if (c == 0) check_points_equal(got[2].cloud->points(), *big2);
    }
    // Nothing else is queued for them: the next message is the answer to a request.
    for (auto& c : clients) CHECK(ask(c, {{"class", "VERSION"}}).cls == "VERSION");
    REQUIRE(f.wait_until([&](const auto& s) { return s.clients == clients.size(); }));
    CHECK(f.stats().frames_dropped == 0);
    clients.clear();
    CHECK(f.wait_all_closed());
}

TEST_CASE("a stalled client's half sweeps are dropped whole and reported, while a reader gets every one byte-exact",
          "[control][large][queue]") {
    ControlServerOptions options;
    options.max_queued_frames = 3;
    ServerFixture f(options);
    const auto fields = r2d::client::FieldSet::all();
    Connection reader = f.connect();
    Connection stalled = f.connect();
    REQUIRE(ask(reader, watch_sweeps(fields)).cls == "WATCH");
    REQUIRE(ask(stalled, watch_sweeps(fields)).cls == "WATCH");

    // 100k points (2.8 MB) is far more than the socket buffers hold: the stalled client's first
    // frame stays in flight, the next ones wait, and beyond 3 waiting the oldest go.
    constexpr int kFrames = 7;
    std::vector<r2d::daemon::CloudFramePtr> frames;
    for (int k = 0; k < kFrames; ++k) {
        frames.push_back(make_frame(CloudKind::half_sweep, 360 * static_cast<std::uint64_t>(k + 1), 100'000));
        f.on_io([&] { f.server().publish_cloud(frames.back()); });
        const Message m = next_cloud(reader);  // the reader keeps up: its queue never fills
        REQUIRE(m.cloud->header.first_scan == frames.back()->first_scan);
        REQUIRE(m.cloud->payload == whole_payload(*frames.back(), fields));
        REQUIRE(m.cloud->header.dropped == 0);
    }
    // Frame 0 in flight, 4..6 waiting, 1..3 dropped.
    const auto during = f.stats();
    CHECK(during.frames_dropped == 3);
    CHECK(during.bytes_dropped == wire_bytes(*frames[1], fields) + wire_bytes(*frames[2], fields) + wire_bytes(*frames[3], fields));

    const Message first = next_cloud(stalled);
    CHECK(first.cloud->header.first_scan == frames[0]->first_scan);
    CHECK(first.cloud->payload == whole_payload(*frames[0], fields));
    CHECK(first.cloud->header.dropped == 0);  // the drops came after its header went out
    const Message report = stalled.read(kReadLimit);
    REQUIRE(report.cls == "DROPPED");
    CHECK(report.json["frames"] == 3);
    CHECK(report.json["bytes"] == during.bytes_dropped);
    CHECK(report.json["total_frames"] == 3);
    for (int k = 4; k < kFrames; ++k) {
        const Message m = stalled.read(kReadLimit);
        REQUIRE(m.cls == "CLOUD");
        CHECK(m.cloud->header.first_scan == frames[static_cast<std::size_t>(k)]->first_scan);
        CHECK(m.cloud->payload == whole_payload(*frames[static_cast<std::size_t>(k)], fields));
        CHECK(m.cloud->header.dropped == 3);
    }
    const Message status = stalled.request(r2d::client::StatusRequest{});
    CHECK(status.json["client"]["dropped_frames"] == 3);
    CHECK(status.json["client"]["queued_frames"] == 0);
    CHECK(status.json["client"]["queued_bytes"] == 0);
}

TEST_CASE("the queue's byte bound counts what a waiting half sweep holds (28 bytes a point), not its payload",
          "[control][large][queue]") {
    using r2d::client::Field;
    const auto x_only = fields_of({Field::x});  // 4 bytes a point on the wire, 28 held
    const auto probe = make_frame(CloudKind::half_sweep, 360, 100'000);
    ControlServerOptions options;
    options.max_queued_frames = 100;
    // Room for two waiting frames by what they hold; by their payloads (0.4 MB each) it would
    // be room for seventeen.
    options.max_queued_bytes = held_bytes(*probe, x_only) * 5 / 2;
    ServerFixture f(options);
    Connection stalled = f.connect();
    REQUIRE(ask(stalled, watch_sweeps(x_only)).cls == "WATCH");
    // A receive buffer too small for one frame's payload, so the first stays in flight.
    const int small = 16 * 1024;
    ::setsockopt(stalled.fd(), SOL_SOCKET, SO_RCVBUF, &small, sizeof small);

    constexpr int kFrames = 6;
    std::vector<r2d::daemon::CloudFramePtr> frames;
    for (int k = 0; k < kFrames; ++k) frames.push_back(make_frame(CloudKind::half_sweep, 360 * static_cast<std::uint64_t>(k + 1), 100'000));
    for (const auto& frame : frames) f.on_io([&] { f.server().publish_cloud(frame); });
    // Frame 0 in flight, 4 and 5 waiting, 1..3 dropped. Its STATUS is computed when the request
    // is read and answered after the frames (answers do not pass them).
    const std::uint64_t requests_before = f.stats().requests;
    stalled.send({{"class", "STATUS"}});
    wait_requests(f, requests_before + 1);
    CHECK(f.stats().frames_dropped == 3);

    const Message first = next_cloud(stalled);
    CHECK(first.cloud->header.first_scan == frames[0]->first_scan);
    CHECK(first.cloud->payload == whole_payload(*frames[0], x_only));
    const Message report = stalled.read(kReadLimit);
    REQUIRE(report.cls == "DROPPED");
    CHECK(report.json["frames"] == 3);
    CHECK(report.json["bytes"] == wire_bytes(*frames[1], x_only) + wire_bytes(*frames[2], x_only) + wire_bytes(*frames[3], x_only));
    for (const std::size_t k : {4U, 5U}) {
        const Message m = stalled.read(kReadLimit);
        REQUIRE(m.cls == "CLOUD");
        CHECK(m.cloud->header.first_scan == frames[k]->first_scan);
        CHECK(m.cloud->payload == whole_payload(*frames[k], x_only));
    }
    const Message status = stalled.read(kReadLimit);
    REQUIRE(status.cls == "STATUS");
    CHECK(status.json["client"]["queued_frames"] == 2);
    CHECK(status.json["client"]["queued_bytes"] == held_bytes(*frames[4], x_only) + held_bytes(*frames[5], x_only));
    CHECK(status.json["client"]["dropped_frames"] == 3);
}

TEST_CASE("scan frames and pushed events pass waiting half sweeps, answers and what follows them keep their place",
          "[control][large][order]") {
    ServerFixture f;
    Connection c = f.connect();
    REQUIRE(ask(c, watch_sweeps(r2d::client::FieldSet::all(), true, true)).cls == "WATCH");
    const int small = 16 * 1024;
    ::setsockopt(c.fd(), SOL_SOCKET, SO_RCVBUF, &small, sizeof small);
    const auto sweep = [](std::uint64_t seq) { return make_frame(CloudKind::half_sweep, seq, 100'000); };
    const auto scan = [](std::uint64_t seq) { return make_frame(CloudKind::scan, seq, 1081); };
    const auto publish = [&](const r2d::daemon::CloudFramePtr& frame) { f.on_io([&] { f.server().publish_cloud(frame); }); };
    const auto event = [&](int n) { f.on_io([&] { f.server().publish_event({{"class", "SWEEP"}, {"n", n}}); }); };

    // The client does not read while all of this is queued.
    publish(sweep(1000));  // in flight: it started before anything else came
    publish(sweep(2000));
    publish(scan(10));
    event(1);
    publish(scan(11));
    publish(sweep(3000));
    publish(scan(12));
    // An answer waits for the half sweeps queued before it, and what comes after it waits too.
    const std::uint64_t requests_before = f.stats().requests;
    c.send({{"class", "VERSION"}, {"id", 7}});
    wait_requests(f, requests_before + 1);
    publish(scan(13));
    publish(sweep(4000));
    event(2);

    std::vector<std::string> order;
    while (order.size() < 11) {
        const Message m = c.read(kReadLimit);
        if (m.cls == "CLOUD") {
            const auto& h = m.cloud->header;
            order.push_back((h.kind == r2d::client::CloudKind::scan ? "scan " : "sweep ") + std::to_string(h.first_scan));
            if (h.kind == r2d::client::CloudKind::sweep) CHECK(m.cloud->payload == whole_payload(*sweep(h.first_scan), r2d::client::FieldSet::all()));
        } else if (m.cls == "SWEEP") {
            order.push_back("event " + std::to_string(m.json["n"].get<int>()));
        } else {
            order.push_back(m.cls);
        }
    }
    const std::vector<std::string> expected = {"sweep 1000", "scan 10",    "event 1", "scan 11", "scan 12", "sweep 2000",
                                               "sweep 3000", "VERSION",    "scan 13", "event 2", "sweep 4000"};
    CHECK(order == expected);
    CHECK(f.stats().frames_dropped == 0);
}
