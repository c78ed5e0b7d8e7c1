// docs/protocol.md as a table: every request class answered with its own class and its "id"
// echoed, and every ERROR the server and the request parser produce, with the exact `request`,
// `field` and `reason` the protocol's ERROR table promises and the `message` built from them.
// The in-process server with the scripted backend (control_test_util.hpp); the refusals only
// the real daemon produces are in test_r2dlidard_protocol.cpp.
#include "control_test_util.hpp"

#include <catch2/catch.hpp>

#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#include <cstdio>
#include <limits>

using namespace std::chrono_literals;
using r2d::client::ClientError;
using r2d::client::Connection;
using r2d::client::Message;
using r2d::daemon::ControlServerOptions;
using r2d::test::ask_raw;
using r2d::test::kReadLimit;
using r2d::test::ServerFixture;
using nlohmann::json;

namespace {


/// What an ERROR must carry: "" for `request` or `field` means the member must be absent.
struct ExpectedError {
    std::string request;
    std::string field;
    std::string reason;   ///< the exact reason, or its start when `prefix` is set
    bool prefix = false;
};

void check_error(const Message& m, const ExpectedError& want) {
    INFO(m.json.dump());
    REQUIRE(m.cls == "ERROR");
    CHECK(m.json.contains("request") == !want.request.empty());
    CHECK(m.json.value("request", std::string()) == want.request);
    CHECK(m.json.contains("field") == !want.field.empty());
    CHECK(m.json.value("field", std::string()) == want.field);
    const std::string reason = m.json.value("reason", std::string());
    if (want.prefix) CHECK(reason.rfind(want.reason, 0) == 0);
    else CHECK(reason == want.reason);
    // The message: the request class, the field quoted, the reason.
    std::string message;
    if (!want.request.empty()) message = want.request + ": ";
    if (!want.field.empty()) message += "\"" + want.field + "\" ";
    CHECK(m.json.value("message", std::string()) == message + reason);
}

const std::string kKnownClasses = "unknown class (known: VERSION, DEVICES, STATUS, CONFIG, WATCH, MODE, CALIBRATE, PTU)";
const std::string kFieldNames = "x, y, z, intensity, t, scan, beam";

}  // namespace

TEST_CASE("every request class is answered with its own class and the request's id", "[control][protocol]") {
    ServerFixture f;
    Connection c = f.connect();
    const std::vector<std::pair<std::string, std::string>> requests = {
        {"VERSION", R"({"class":"VERSION"})"},
        {"DEVICES", R"({"class":"DEVICES"})"},
        {"STATUS", R"({"class":"STATUS"})"},
        {"CONFIG", R"({"class":"CONFIG"})"},
        {"WATCH", R"({"class":"WATCH","events":true})"},
        {"MODE", R"({"class":"MODE","mode":"idle"})"},
        {"CALIBRATE", R"({"class":"CALIBRATE","action":"query"})"},
        {"PTU", R"({"class":"PTU","action":"halt"})"},
    };
    // An integer, a negative integer, strings of exactly 64 characters (ASCII, and two-byte
    // UTF-8: 128 bytes), the empty string.
    std::string accented;
    for (int i = 0; i < 64; ++i) accented += "\xc3\xa9";
    const std::vector<json> ids = {json(7), json(-3), json(std::string(64, 'i')), json(accented), json("")};
    for (const auto& [cls, line] : requests) {
        for (const json& id : ids) {
            json request = json::parse(line);
            request["id"] = id;
            INFO(request.dump());
            const Message m = ask_raw(c, request.dump());
            CHECK(m.cls == cls);
            CHECK(m.json.at("id") == id);
        }
        // Without an id, the answer has none.
        const Message m = ask_raw(c, line);
        CHECK(m.cls == cls);
        CHECK_FALSE(m.json.contains("id"));
    }
    // The members each answer is documented with.
    CHECK(ask_raw(c, R"({"class":"VERSION"})").json.contains("proto_major"));
    CHECK(ask_raw(c, R"({"class":"DEVICES"})").json.at("devices").is_array());
    const Message status = ask_raw(c, R"({"class":"STATUS"})");
    for (const char* key : {"dropped_frames", "dropped_bytes", "dropped_messages", "queued_frames", "queued_bytes",
                            "queued_messages", "bytes_sent", "watch"})
        CHECK(status.json.at("client").contains(key));
    for (const char* key : {"clients", "clients_accepted", "clients_refused", "frames_published", "frames_dropped",
                            "messages_dropped", "bytes_sent"})
        CHECK(status.json.at("server").contains(key));
    CHECK(ask_raw(c, R"({"class":"CONFIG"})").json.at("config").is_object());
    const Message watch = ask_raw(c, R"({"class":"WATCH"})");
    for (const char* key : {"enable", "scans", "sweeps", "status", "events", "fields"}) CHECK(watch.json.contains(key));
    CHECK(f.stats().errors == 0);
}

TEST_CASE("every ERROR of the protocol's table, with its request, field, reason and message", "[control][protocol][errors]") {
    ServerFixture f;
    Connection c = f.connect();
    struct Case {
        std::string line;
        ExpectedError error;
    };
    const std::vector<Case> cases = {
        // Not JSON, or not a request object.
        {R"({"class":"STATUS")", {"", "", "malformed JSON: ", true}},
        // A NUL byte anywhere: nlohmann's parser would stop there and take what came before.
        {std::string("{\"class\":\"VERSION\"}\0", 20), {"", "", "malformed JSON: a NUL byte at byte 20"}},
        {std::string("{\"class\":\"PTU\",\"action\":\"halt\"}\0{\"class\":\"MODE\",\"mode\":\"capture\"}", 65),
         {"", "", "malformed JSON: a NUL byte at byte 32"}},
        {std::string("{\"class\":\"ST\0ATUS\"}", 19), {"", "", "malformed JSON: a NUL byte at byte 13"}},
        {"\xef\xbb\xbf\xff", {"", "", "malformed JSON: ", true}},
        // Nesting no request has: refused before it is parsed (copies of deep values recurse).
        {R"({"class":"STATUS","x":)" + std::string(17, '[') + std::string(17, ']') + "}",
         {"", "", "malformed JSON: nested deeper than 16 levels"}},
        {R"(17)", {"", "", "a request must be a JSON object with a \"class\""}},
        {R"(null)", {"", "", "a request must be a JSON object with a \"class\""}},
        // The id.
        {R"({"class":"STATUS","id":true})", {"", "id", "must be an integer or a string of at most 64 characters"}},
        {R"({"class":"STATUS","id":[1]})", {"", "id", "must be an integer or a string of at most 64 characters"}},
        {R"({"class":"STATUS","id":null})", {"", "id", "must be an integer or a string of at most 64 characters"}},
        {R"({"class":"STATUS","id":")" + std::string(65, 'i') + R"("})",
         {"", "id", "must be an integer or a string of at most 64 characters"}},
        {R"({"class":"STATUS","id":")" + std::string(64, 'i') + "\xe2\x82\xac" + R"("})",  // 65 characters, 67 bytes
         {"", "id", "must be an integer or a string of at most 64 characters"}},
        // The class.
        {R"({"id":1})", {"", "class", "missing"}},
        {R"({"class":["STATUS"]})", {"", "class", "must be a string"}},
        {R"({"class":""})", {"", "class", kKnownClasses}},
        {R"({"class":"CLOUD"})", {"", "class", kKnownClasses}},  // a class the daemon sends, not a request
        {R"({"class":"ERROR"})", {"", "class", kKnownClasses}},
        // Unknown members: the classes without members, and those with.
        {R"({"class":"VERSION","release":"1"})", {"VERSION", "release", "unknown field (this class takes none)"}},
        {R"({"class":"DEVICES","name":"lidar"})", {"DEVICES", "name", "unknown field (this class takes none)"}},
        {R"({"class":"STATUS","client":true})", {"STATUS", "client", "unknown field (this class takes none)"}},
        {R"({"class":"CONFIG","lidar":{}})", {"CONFIG", "lidar", "unknown field (this class takes none)"}},
        {R"({"class":"WATCH","Scans":true})",
         {"WATCH", "Scans", "unknown field (known: enable, scans, sweeps, status, events, fields)"}},
        {R"({"class":"MODE","mode":"idle","speed":20})", {"MODE", "speed", "unknown field (known: mode, speed_deg_s)"}},
        {R"({"class":"CALIBRATE","action":"query","id":1,"progress":1})",
         {"CALIBRATE", "progress", "unknown field (known: action, sweeps)"}},
        {R"({"class":"PTU","action":"goto","pan_deg":1,"pan":1})",
         {"PTU", "pan", "unknown field (known: action, pan_deg, tilt_deg, speed_deg_s)"}},
        // WATCH's members.
        {R"({"class":"WATCH","enable":0})", {"WATCH", "enable", "must be true or false"}},
        {R"({"class":"WATCH","events":"false"})", {"WATCH", "events", "must be true or false"}},
        {R"({"class":"WATCH","fields":{"x":true}})",
         {"WATCH", "fields", "must be a non-empty array of field names (" + kFieldNames + ")"}},
        {R"({"class":"WATCH","fields":["x",null]})",
         {"WATCH", "fields", "must be a non-empty array of field names (" + kFieldNames + ")"}},
        {R"({"class":"WATCH","fields":["X"]})", {"WATCH", "fields", "unknown field 'X' (known: " + kFieldNames + ")"}},
        {R"({"class":"WATCH","fields":["beam","z","beam"]})", {"WATCH", "fields", "field 'beam' named twice"}},
        // MODE's members.
        {R"({"class":"MODE","id":"m"})", {"MODE", "mode", "missing: give \"mode\", \"speed_deg_s\" or both"}},
        {R"({"class":"MODE","mode":"Capture"})", {"MODE", "mode", "must be one of \"idle\", \"capture\", \"calibrate\""}},
        {R"({"class":"MODE","mode":null})", {"MODE", "mode", "must be one of \"idle\", \"capture\", \"calibrate\""}},
        {R"({"class":"MODE","speed_deg_s":100.0001})", {"MODE", "speed_deg_s", "must be a number in (0, 100]"}},
        {R"({"class":"MODE","speed_deg_s":true})", {"MODE", "speed_deg_s", "must be a number in (0, 100]"}},
        {R"({"class":"MODE","mode":"idle","speed_deg_s":-0.0})", {"MODE", "speed_deg_s", "must be a number in (0, 100]"}},
        // CALIBRATE's members.
        {R"({"class":"CALIBRATE","sweeps":2})", {"CALIBRATE", "action", "missing: one of \"start\", \"cancel\", \"query\""}},
        {R"({"class":"CALIBRATE","action":0})", {"CALIBRATE", "action", "must be one of \"start\", \"cancel\", \"query\""}},
        {R"({"class":"CALIBRATE","action":"start","sweeps":-1})", {"CALIBRATE", "sweeps", "must be an integer in [1, 100]"}},
        {R"({"class":"CALIBRATE","action":"start","sweeps":-9223372036854775808})",
         {"CALIBRATE", "sweeps", "must be an integer in [1, 100]"}},
        {R"({"class":"CALIBRATE","action":"start","sweeps":"2"})", {"CALIBRATE", "sweeps", "must be an integer in [1, 100]"}},
        {R"({"class":"CALIBRATE","action":"start","sweeps":2.0})", {"CALIBRATE", "sweeps", "must be an integer in [1, 100]"}},
        {R"({"class":"CALIBRATE","action":"cancel","sweeps":2})", {"CALIBRATE", "sweeps", "only with \"action\": \"start\""}},
        // PTU's members.
        {R"({"class":"PTU","pan_deg":1})", {"PTU", "action", "missing: one of \"goto\", \"halt\""}},
        {R"({"class":"PTU","action":["goto"]})", {"PTU", "action", "must be one of \"goto\", \"halt\""}},
        {R"({"class":"PTU","action":"goto","speed_deg_s":10})",
         {"PTU", "pan_deg", "missing: \"goto\" needs \"pan_deg\", \"tilt_deg\" or both"}},
        {R"({"class":"PTU","action":"goto","pan_deg":-180.5})", {"PTU", "pan_deg", "must be a number in [-180, 180]"}},
        {R"({"class":"PTU","action":"goto","tilt_deg":90.25})", {"PTU", "tilt_deg", "must be a number in [-90, 90]"}},
        {R"({"class":"PTU","action":"goto","tilt_deg":"up"})", {"PTU", "tilt_deg", "must be a number in [-90, 90]"}},
        {R"({"class":"PTU","action":"goto","pan_deg":0,"speed_deg_s":101})", {"PTU", "speed_deg_s", "must be a number in (0, 100]"}},
        {R"({"class":"PTU","action":"halt","tilt_deg":0})", {"PTU", "tilt_deg", "not taken by \"halt\""}},
        {R"({"class":"PTU","action":"halt","speed_deg_s":5})", {"PTU", "speed_deg_s", "not taken by \"halt\""}},
        // Refused by the daemon (the scripted backend's refusals): the class and the field named.
        {R"({"class":"CALIBRATE","action":"cancel"})", {"CALIBRATE", "action", "no calibration is running"}},
        {R"({"class":"PTU","action":"goto","tilt_deg":31.5})", {"PTU", "tilt_deg", "outside the PTU's tilt range [-47, 31]"}},
        {R"({"class":"MODE","speed_deg_s":50.5})", {"MODE", "speed_deg_s", "above the PTU's 50 deg/s"}},
    };
    for (const Case& k : cases) {
        INFO(k.line);
        check_error(ask_raw(c, k.line), k.error);
    }
    // The connection stayed open through all of them, and each was counted.
    CHECK(c.request(r2d::client::StatusRequest{}).cls == "STATUS");
    const auto s = f.stats();
    CHECK(s.clients == 1);
    CHECK(s.errors == cases.size());
    // Only the three valid requests reached the backend.
    CHECK(f.on_io([&] { return f.backend.modes.size() + f.backend.calibrations.size() + f.backend.ptu_requests.size(); }) == 3);
}

TEST_CASE("an ERROR carries the request's id when the id was valid, whichever the refusal", "[control][protocol][errors]") {
    ServerFixture f;
    Connection c = f.connect();
    const std::vector<std::string> lines = {
        R"({"class":"FLY","id":"a"})",                                    // unknown class
        R"({"id":"a"})",                                                  // no class
        R"({"class":"WATCH","scans":1,"id":"a"})",                        // wrong type
        R"({"class":"MODE","mode":"idle","x":1,"id":"a"})",               // unknown member
        R"({"class":"CALIBRATE","action":"cancel","id":"a"})",            // refused by the backend
        R"({"class":"PTU","action":"goto","tilt_deg":-60,"id":"a"})",     // refused by the backend
    };
    for (const std::string& line : lines) {
        INFO(line);
        const Message m = ask_raw(c, line);
        REQUIRE(m.cls == "ERROR");
        CHECK(m.json.at("id") == "a");
    }
    // An invalid id is not echoed (it is the error), nor is an id in a line that does not parse.
    for (const std::string& line : {std::string(R"({"class":"STATUS","id":1.5})"), std::string(R"({"class":"STATUS","id":"a")")}) {
        INFO(line);
        const Message m = ask_raw(c, line);
        REQUIRE(m.cls == "ERROR");
        CHECK_FALSE(m.json.contains("id"));
    }
}

TEST_CASE("the line cap's and the client limit's ERRORs read as the protocol says", "[control][protocol][errors]") {
    ControlServerOptions options;
    options.max_request_bytes = 100;
    options.max_clients = 2;
    ServerFixture f(options);
    Connection a = f.connect();
    check_error(ask_raw(a, R"({"class":"STATUS","id":")" + std::string(120, 'i') + "\"}"),
                {"", "", "request longer than 100 bytes; the rest of the line was discarded"});
    // A line over the cap made of NUL bytes and invalid UTF-8: the same ERROR, once.
    check_error(ask_raw(a, std::string(150, '\0') + std::string(150, '\xff')),
                {"", "", "request longer than 100 bytes; the rest of the line was discarded"});
    CHECK(ask_raw(a, R"({"class":"VERSION","id":1})").json.at("id") == 1);

    Connection b = f.connect();
    try {
        (void)f.connect();
        FAIL("a third client was accepted");
    } catch (const ClientError& e) {
        // The refused client's only line is that ERROR (Connection puts it in the exception).
        CHECK(e.kind() == ClientError::Kind::connect);
        CHECK_THAT(e.what(), Catch::Contains("too many clients (2 connected); try again later"));
    }
    // Read by hand, the refusal is an ERROR object without request or field, then end of stream.
    const int fd = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
    REQUIRE(fd >= 0);
    sockaddr_un addr{};
    addr.sun_family = AF_UNIX;
    std::snprintf(addr.sun_path, sizeof addr.sun_path, "%s", f.socket_path().c_str());
    REQUIRE(::connect(fd, reinterpret_cast<const sockaddr*>(&addr), sizeof addr) == 0);
    std::string got;
    char buf[512];
    for (ssize_t n; (n = ::recv(fd, buf, sizeof buf, 0)) > 0;) got.append(buf, static_cast<std::size_t>(n));
    ::close(fd);
    REQUIRE_FALSE(got.empty());
    REQUIRE(got.back() == '\n');
    const json refusal = json::parse(got.substr(0, got.size() - 1));
    CHECK(refusal.at("class") == "ERROR");
    CHECK(refusal.at("reason") == "too many clients (2 connected); try again later");
    CHECK(refusal.at("message") == refusal.at("reason"));
    CHECK_FALSE(refusal.contains("request"));
    CHECK_FALSE(refusal.contains("field"));
    CHECK(f.stats().clients_refused == 2);
}

TEST_CASE("a backend that throws on a command is an internal error naming the class", "[control][protocol][errors]") {
    ServerFixture f;
    f.on_io([&] { f.backend.throw_from_status = true; });
    Connection c = f.connect();
    // DEVICES and CONFIG do not touch status(): still answered.
    CHECK(ask_raw(c, R"({"class":"DEVICES"})").cls == "DEVICES");
    const Message m = ask_raw(c, R"({"class":"STATUS","id":3})");
    check_error(m, {"STATUS", "", "internal error: status exploded"});
    CHECK(m.json.at("id") == 3);
    CHECK(ask_raw(c, R"({"class":"CONFIG"})").cls == "CONFIG");
}

TEST_CASE("no line the server sends carries a null: null and non-finite members are left out", "[control][protocol]") {
    ServerFixture f;
    const json with_nulls = {{"mode", "idle"},
                             {"unset", nullptr},
                             {"drift_ppm", std::numeric_limits<double>::quiet_NaN()},
                             {"rate_hz", std::numeric_limits<double>::infinity()},
                             {"nested", {{"time", nullptr}, {"kept", 1}}},
                             {"list", json::array({json{{"gone", nullptr}, {"x", 2.5}}})}};
    const json expected = {{"mode", "idle"}, {"nested", {{"kept", 1}}}, {"list", json::array({json{{"x", 2.5}}})}};
    f.on_io([&] { f.backend.status_object = with_nulls; });
    Connection c = f.connect();
    const auto without_class_and_id = [](json j) {
        j.erase("class");
        j.erase("id");
        return j;
    };
    // An answer (the server adds its own "client" and "server" members to STATUS).
    json answer = without_class_and_id(ask_raw(c, R"({"class":"STATUS","id":1})").json);
    answer.erase("client");
    answer.erase("server");
    CHECK(answer == expected);
    // A pushed STATUS and a pushed event.
    CHECK(ask_raw(c, R"({"class":"WATCH","status":true,"events":true})").cls == "WATCH");
    f.on_io([&] {
        f.server().publish_status(with_nulls);
        json event = with_nulls;
        event["class"] = "BIAS";
        f.server().publish_event(event);
    });
    const Message pushed_status = c.read(kReadLimit);
    CHECK(pushed_status.cls == "STATUS");
    CHECK(without_class_and_id(pushed_status.json) == expected);
    const Message event = c.read(kReadLimit);
    CHECK(event.cls == "BIAS");
    CHECK(without_class_and_id(event.json) == expected);
}
