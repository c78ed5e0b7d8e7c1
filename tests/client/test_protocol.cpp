// The protocol codec without sockets (client/include/r2d/client/protocol.hpp, requests.hpp,
// connection.hpp's MessageDecoder): the CLOUD binary layout byte for byte, header round trips and
// rejections, line framing under every chunking, request round trips, and stream decoding fed
// byte by byte and in random pieces (the result must not depend on how the bytes arrive); and the
// PLY / PCD files of cloud_files.hpp, read back by the independent reader of tests/support.
#include "r2d/client/cloud_files.hpp"
#include "r2d/client/connection.hpp"
#include "r2d/client/protocol.hpp"
#include "r2d/client/requests.hpp"
#include "support/cloud_file_reader.hpp"
#include "support/documented_cloud_file.hpp"
#include "support/live_heap.hpp"

#include <catch2/catch.hpp>

#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <functional>
#include <random>
#include <sstream>

using namespace r2d::client;
using nlohmann::json;

namespace {

std::vector<Point> random_points(std::mt19937& rng, std::size_t n) {
    std::uniform_real_distribution<float> u(-30.0F, 30.0F);
    std::vector<Point> pts(n);
    for (Point& p : pts) {
        p = {u(rng), u(rng), u(rng), std::abs(u(rng)) * 100.0F, std::abs(u(rng)) * 1e-3F, static_cast<std::uint32_t>(rng()),
             static_cast<std::uint16_t>(rng() % 1081)};
    }
    return pts;
}

CloudHeader header_for(const PointLayout& layout, std::size_t count) {
    CloudHeader h;
    h.kind = CloudKind::sweep;
    h.sweep_id = 12;
    h.half = SweepHalf::followed;
    h.complete = false;
    h.incomplete_reason = "lidar reconnected";
    h.stamp_ns = 123456789012345;
    h.stamp_unix_ns = 1797400000123456789;
    h.first_scan = 1000;
    h.last_scan = 1359;
    h.calibration_version = 5;
    h.layout = layout;
    h.count = count;
    h.bytes = count * layout.point_step;
    h.dropped = 4;
    return h;
}

std::vector<std::byte> bytes_of(const std::string& s) {
    std::vector<std::byte> out(s.size());
    std::memcpy(out.data(), s.data(), s.size());
    return out;
}

}  // namespace

TEST_CASE("the field table and the layouts of field selections", "[protocol][layout]") {
    const PointLayout all = PointLayout::for_fields(FieldSet::all());
    REQUIRE(all.fields.size() == 7);
    const std::vector<std::pair<std::string, std::uint32_t>> offsets = {{"x", 0}, {"y", 4}, {"z", 8}, {"intensity", 12},
                                                                        {"t", 16}, {"scan", 20}, {"beam", 24}};
    for (std::size_t i = 0; i < offsets.size(); ++i) {
        CHECK(all.fields[i].name == offsets[i].first);
        CHECK(all.fields[i].offset == offsets[i].second);
        CHECK(all.fields[i].count == 1);
    }
    CHECK(all.fields[5].datatype == Datatype::uint32);
    CHECK(all.fields[6].datatype == Datatype::uint16);
    CHECK(all.point_step == 28);

    const auto layout_of = [](std::initializer_list<Field> fields) {
        FieldSet s;
        for (Field f : fields) s.insert(f);
        return PointLayout::for_fields(s);
    };
    CHECK(layout_of({Field::x, Field::y, Field::z}).point_step == 12);
    CHECK(layout_of({Field::beam}).point_step == 4);
    const PointLayout xb = layout_of({Field::beam, Field::x});
    REQUIRE(xb.fields.size() == 2);
    CHECK(xb.fields[0].name == "x");
    CHECK(xb.fields[1].offset == 4);
    CHECK(xb.point_step == 8);
    CHECK(layout_of({Field::x, Field::y, Field::z, Field::beam}).point_step == 16);

    CHECK(field_from_name("intensity") == Field::intensity);
    CHECK_FALSE(field_from_name("rgb").has_value());
    CHECK(FieldSet::all().names().size() == 7);
}

TEST_CASE("the CLOUD payload is little-endian at the documented offsets, padding zero", "[protocol][layout]") {
    const Point p{1.0F, -2.0F, 0.5F, 100.0F, 0.25F, 0x01020304U, 0x0A0BU};
    std::vector<std::byte> out(28, std::byte{0xEE});
    encode_points(PointLayout::for_fields(FieldSet::all()), std::span<const Point>(&p, 1), out.data());
    const auto at = [&](std::size_t i) { return std::to_integer<unsigned>(out[i]); };
    // 1.0f = 0x3F800000, -2.0f = 0xC0000000, 0.5f = 0x3F000000, 100.0f = 0x42C80000, 0.25f = 0x3E800000
    CHECK((at(0) == 0x00 && at(1) == 0x00 && at(2) == 0x80 && at(3) == 0x3F));
    CHECK((at(4) == 0x00 && at(7) == 0xC0));
    CHECK((at(10) == 0x00 && at(11) == 0x3F));
    CHECK((at(14) == 0xC8 && at(15) == 0x42));
    CHECK((at(18) == 0x80 && at(19) == 0x3E));
    CHECK((at(20) == 0x04 && at(21) == 0x03 && at(22) == 0x02 && at(23) == 0x01));
    CHECK((at(24) == 0x0B && at(25) == 0x0A));
    CHECK((at(26) == 0 && at(27) == 0));
}

TEST_CASE("points survive encode and decode for every field selection", "[protocol][layout]") {
    std::mt19937 rng(7);
    const auto pts = random_points(rng, 300);
    for (std::uint32_t bits = 1; bits < (1U << field_count); ++bits) {
        const FieldSet set = FieldSet::from_bits(bits);
        const PointLayout layout = PointLayout::for_fields(set);
        std::vector<std::byte> payload(pts.size() * layout.point_step);
        encode_points(layout, std::span<const Point>(pts), payload.data());
        const auto back = decode_points(header_for(layout, pts.size()), payload);
        REQUIRE(back.size() == pts.size());
        for (std::size_t i = 0; i < pts.size(); ++i) {
            INFO("fields " << bits << " point " << i);
            REQUIRE(back[i].x_m == (set.contains(Field::x) ? pts[i].x_m : 0.0F));
            REQUIRE(back[i].y_m == (set.contains(Field::y) ? pts[i].y_m : 0.0F));
            REQUIRE(back[i].z_m == (set.contains(Field::z) ? pts[i].z_m : 0.0F));
            REQUIRE(back[i].intensity == (set.contains(Field::intensity) ? pts[i].intensity : 0.0F));
            REQUIRE(back[i].t_s == (set.contains(Field::t) ? pts[i].t_s : 0.0F));
            REQUIRE(back[i].scan == (set.contains(Field::scan) ? pts[i].scan : 0U));
            REQUIRE(back[i].beam == (set.contains(Field::beam) ? pts[i].beam : 0U));
        }
    }
}

TEST_CASE("a decoder skips fields it does not know or whose type changed", "[protocol][layout]") {
    // A newer daemon's layout: "ring" (unknown) first, and beam as uint32 (not what 1.0 says).
    CloudHeader h;
    h.layout.fields = {{"ring", 0, Datatype::uint8, 1}, {"x", 4, Datatype::float32, 1}, {"beam", 8, Datatype::uint32, 1}};
    h.layout.point_step = 12;
    h.count = 1;
    h.bytes = 12;
    std::vector<std::byte> payload(12);
    const float x = 2.5F;
    std::memcpy(payload.data() + 4, &x, 4);
    payload[8] = std::byte{7};
    const auto pts = decode_points(h, payload);
    REQUIRE(pts.size() == 1);
    CHECK(pts[0].x_m == 2.5F);
    CHECK(pts[0].beam == 0);
}

TEST_CASE("a scan frame's received_ns round-trips, on the wire and through the server's per-client prefix", "[protocol][header]") {
    CloudHeader h = header_for(PointLayout::for_fields(FieldSet::all()), 1081);
    h.kind = CloudKind::scan;
    h.complete = true;
    h.incomplete_reason.clear();
    h.first_scan = h.last_scan = 51234;
    h.received_ns = h.stamp_ns + 25'012'345;  // the last ray of a 25 ms scan, read a little later
    const json j = h.to_json();
    REQUIRE(j.contains("received_ns"));
    CHECK(j["received_ns"] == *h.received_ns);
    CHECK(h.to_json_without_dropped()["received_ns"] == *h.received_ns);
    // Through text, as a client reads it.
    auto back = CloudHeader::from_json(json::parse(j.dump()));
    REQUIRE(back.has_value());
    const CloudHeader& b = *back;
    REQUIRE(b.received_ns.has_value());
    CHECK(*b.received_ns == *h.received_ns);
    CHECK(b.stamp_ns == h.stamp_ns);
    // CLOCK_MONOTONIC can be small on a freshly booted host, and nothing forbids 0.
    h.received_ns = 0;
    auto zero = CloudHeader::from_json(h.to_json());
    REQUIRE(zero.has_value());
    CHECK(zero->received_ns == std::optional<std::int64_t>(0));
}

TEST_CASE("a frame's tilt and its source round-trip, an older daemon's frame has none, bad ones are refused",
          "[protocol][header]") {
    CloudHeader h = header_for(PointLayout::for_fields(FieldSet::all()), 1081);
    CHECK_FALSE(h.to_json().contains("tilt_deg"));  // as from a 1.3 daemon
    auto none = CloudHeader::from_json(h.to_json());
    REQUIRE(none.has_value());
    CHECK_FALSE(none->tilt_deg.has_value());
    h.tilt_deg = -3.7512;
    h.tilt_source = TiltSource::measured;
    const json j = h.to_json();
    CHECK(j["tilt_deg"] == -3.7512);
    CHECK(j["tilt_source"] == "measured");
    auto back = CloudHeader::from_json(json::parse(j.dump()));
    REQUIRE(back.has_value());
    CHECK(back->tilt_deg == std::optional<double>(-3.7512));
    CHECK(back->tilt_source == TiltSource::measured);
    for (const auto& change : std::vector<std::function<void(json&)>>{
             [](json& x) { x.erase("tilt_source"); }, [](json& x) { x.erase("tilt_deg"); },
             [](json& x) { x["tilt_deg"] = "-3.75"; }, [](json& x) { x["tilt_source"] = "guessed"; },
             [](json& x) { x["tilt_source"] = 1; }}) {
        json bad = j;
        change(bad);
        auto r = CloudHeader::from_json(bad);
        CAPTURE(bad.dump());
        REQUIRE_FALSE(r.has_value());
        CHECK(r.error().message.find("tilt_") != std::string::npos);
    }
}

TEST_CASE("CLOUD headers round-trip and bad ones are refused with a reason", "[protocol][header]") {
    const CloudHeader h = header_for(PointLayout::for_fields(FieldSet::all()), 1081);
    const json j = h.to_json();
    CHECK(j["class"] == "CLOUD");
    CHECK(j["frame"] == "r2d_pan");
    CHECK(j["height"] == 1);
    CHECK(j["width"] == 1081);
    CHECK(j["is_bigendian"] == false);
    CHECK(j["fields"][6]["datatype"] == 4);
    CHECK_FALSE(h.to_json_without_dropped().contains("dropped"));
    auto back = CloudHeader::from_json(j);
    REQUIRE(back.has_value());
    const CloudHeader& b = *back;
    CHECK(b.kind == h.kind);
    CHECK(b.sweep_id == 12);
    CHECK(b.half == SweepHalf::followed);
    CHECK_FALSE(b.complete);
    CHECK(b.incomplete_reason == "lidar reconnected");
    CHECK(b.stamp_ns == h.stamp_ns);
    CHECK(b.stamp_unix_ns == h.stamp_unix_ns);
    CHECK(b.first_scan == 1000);
    CHECK(b.last_scan == 1359);
    CHECK(b.calibration_version == 5);
    CHECK(b.layout == h.layout);
    CHECK(b.count == 1081);
    CHECK(b.bytes == 1081 * 28);
    CHECK(b.dropped == 4);
    // A sweep frame carries no received_ns, and none comes back.
    CHECK_FALSE(j.contains("received_ns"));
    CHECK_FALSE(b.received_ns.has_value());

    const auto refused = [&](const std::function<void(json&)>& change) {
        json bad = j;
        change(bad);
        auto r = CloudHeader::from_json(bad);
        if (!r) {
            CHECK_FALSE(r.error().message.empty());
            return true;
        }
        return false;
    };
    CHECK(refused([](json& x) { x["bytes"] = 1081 * 28 + 1; }));
    CHECK(refused([](json& x) { x["bytes"] = "30268"; }));
    CHECK(refused([](json& x) { x.erase("count"); }));
    CHECK(refused([](json& x) { x["count"] = -1; }));
    CHECK(refused([](json& x) { x["kind"] = "frame"; }));
    CHECK(refused([](json& x) { x["half"] = 1; }));
    CHECK(refused([](json& x) { x["complete"] = "yes"; }));
    CHECK(refused([](json& x) { x["fields"] = "x"; }));
    CHECK(refused([](json& x) { x["fields"][6]["offset"] = 27; }));  // beam would end past point_step
    CHECK(refused([](json& x) { x["fields"][0]["datatype"] = 9; }));
    CHECK(refused([](json& x) { x["fields"][0]["count"] = 0; }));
    CHECK(refused([](json& x) { x["is_bigendian"] = true; }));
    CHECK(refused([](json& x) { x["class"] = "STATUS"; }));
    // Refused like every other bad header, not thrown: a type error must not escape.
    CHECK(refused([](json& x) { x["class"] = 7; }));
    CHECK(refused([](json& x) { x["class"] = json::array({"CLOUD"}); }));
    CHECK(refused([](json& x) { x.erase("class"); }));
    CHECK(refused([](json& x) { x["received_ns"] = "123"; }));
    CHECK(refused([](json& x) { x["received_ns"] = 1.5; }));
    CHECK(refused([](json& x) {
        x["count"] = std::numeric_limits<std::uint64_t>::max() / 2;  // count * point_step overflows
    }));
    // Unknown members are a newer minor version's additions: accepted.
    CHECK_FALSE(refused([](json& x) { x["colour"] = "blue"; }));
}

TEST_CASE("line framing: caps, CRLF, and the same lines whatever the chunking", "[protocol][framing]") {
    constexpr std::size_t cap = 16;
    const std::string stream = std::string("short\n") + std::string(cap, 'a') + "\n" + std::string(cap, 'b') + "\r\n" +
                               std::string(cap + 1, 'c') + "\n" + std::string(cap + 1, 'd') + "\r\n" + std::string(200, 'e') +
                               "\nafter\n\n" + "tail";
    const std::vector<std::pair<std::string, bool>> expected = {{"short", false},         {std::string(cap, 'a'), false},
                                                                {std::string(cap, 'b'), false}, {"", true},
                                                                {"", true},               {"", true},
                                                                {"after", false},         {"", false}};
    const auto run = [&](const std::vector<std::size_t>& cuts) {
        LineFramer framer(cap);
        std::vector<std::pair<std::string, bool>> got;
        std::size_t start = 0;
        for (std::size_t k = 0; k <= cuts.size(); ++k) {
            const std::size_t end = k < cuts.size() ? cuts[k] : stream.size();
            std::span<const char> chunk(stream.data() + start, end - start);
            while (!chunk.empty()) {
                std::size_t used = 0;
                auto line = framer.feed(chunk, used);
                chunk = chunk.subspan(used);
                if (line) got.emplace_back(line->text, line->too_long);
            }
            start = end;
        }
        CHECK(framer.pending() == std::string("tail").size());
        return got;
    };
    CHECK(run({}) == expected);
    std::vector<std::size_t> every_byte;
    for (std::size_t i = 1; i < stream.size(); ++i) every_byte.push_back(i);
    CHECK(run(every_byte) == expected);
    std::mt19937 rng(3);
    for (int trial = 0; trial < 50; ++trial) {
        std::vector<std::size_t> cuts;
        for (std::size_t at = 1 + rng() % 9; at < stream.size(); at += 1 + rng() % 9) cuts.push_back(at);
        CHECK(run(cuts) == expected);
    }
}

TEST_CASE("a too-long line is reported before its end arrives, and never buffered", "[protocol][framing]") {
    LineFramer framer(8);
    const std::string big(10'000, 'x');
    std::size_t used = 0;
    auto line = framer.feed(big, used);
    REQUIRE(line);
    CHECK(line->too_long);
    CHECK(framer.pending() == 0);
    // The rest of it is consumed without another report, then framing resumes.
    std::string rest = big.substr(used) + "\nok\n";
    std::span<const char> chunk(rest);
    std::vector<std::string> lines;
    while (!chunk.empty()) {
        auto l = framer.feed(chunk, used);
        chunk = chunk.subspan(used);
        if (l) {
            CHECK_FALSE(l->too_long);
            lines.push_back(l->text);
        }
    }
    CHECK(lines == std::vector<std::string>{"ok"});
}

TEST_CASE("every request type round-trips through to_json and parse_request", "[protocol][requests]") {
    WatchRequest w;
    w.scans = true;
    w.events = true;
    w.fields = FieldSet::from_bits(0b1000111);
    ModeRequest m{Mode::calibrate, 12.5};
    CalibrateRequest c{CalibrateAction::start, 3};
    PtuRequest p{PtuAction::go_to, -45.0, 3.75, 10.0};
    const std::vector<Request> requests = {VersionRequest{}, DevicesRequest{}, StatusRequest{}, ConfigRequest{}, w,
                                           m, c, p, PtuRequest{PtuAction::halt, {}, {}, {}}, ModeRequest{{}, 1.0}};
    for (const Request& r : requests) {
        const std::string line = dump_line(to_json(r, json("req-1")));
        INFO(line);
        auto parsed = parse_request(line);
        REQUIRE(parsed);
        const ParsedRequest& pr = *parsed;
        CHECK(pr.id == json("req-1"));
        CHECK(request_class(pr.request) == request_class(r));
        CHECK(dump_line(to_json(pr.request)) == dump_line(to_json(r)));
    }
    const auto watch = std::get<WatchRequest>(parse_request(dump_line(to_json(w))).value().request);
    CHECK(watch.fields == w.fields);
    CHECK(watch.fields.names() == std::vector<std::string>{"x", "y", "z", "beam"});
}

TEST_CASE("error objects name the request, the field and the reason", "[protocol][requests]") {
    auto r = parse_request(R"({"class":"PTU","action":"goto","pan_deg":200,"id":5})");
    REQUIRE_FALSE(r);
    const json e = error_json(r.error());
    CHECK(e["class"] == "ERROR");
    CHECK(e["request"] == "PTU");
    CHECK(e["field"] == "pan_deg");
    CHECK(e["reason"] == "must be a number in [-180, 180]");
    CHECK(e["message"] == "PTU: \"pan_deg\" must be a number in [-180, 180]");
    CHECK(e["id"] == 5);
    const json line_error = error_json(parse_request("{oops").error());
    CHECK_FALSE(line_error.contains("field"));
    CHECK_FALSE(line_error.contains("request"));
    CHECK(line_error["reason"].get<std::string>().rfind("malformed JSON", 0) == 0);
}

TEST_CASE("the stream decoder yields the same messages however the bytes arrive", "[protocol][decoder]") {
    std::mt19937 rng(11);
    const auto pts = random_points(rng, 1081);
    const PointLayout layout = PointLayout::for_fields(FieldSet::all());
    CloudHeader h = header_for(layout, pts.size());
    std::vector<std::byte> payload(h.bytes);
    encode_points(layout, std::span<const Point>(pts), payload.data());
    // A payload byte equal to '\n' must not confuse the decoder: force one.
    payload[5] = std::byte{'\n'};
    std::vector<std::byte> stream = bytes_of(dump_line(json{{"class", "VERSION"}, {"proto_major", 1}, {"proto_minor", 0}}) + "\n" +
                                             dump_line(h.to_json()) + "\n");
    stream.insert(stream.end(), payload.begin(), payload.end());
    const auto empty = header_for(layout, 0);
    const auto tail = bytes_of(dump_line(empty.to_json()) + "\n" + dump_line(json{{"class", "STATUS"}, {"mode", "idle"}}) + "\n");
    stream.insert(stream.end(), tail.begin(), tail.end());

    const auto decode = [&](std::size_t max_chunk) {
        MessageDecoder d;
        std::vector<Message> out;
        for (std::size_t at = 0; at < stream.size();) {
            const std::size_t n = std::min<std::size_t>(stream.size() - at, 1 + rng() % max_chunk);
            d.feed(std::span<const std::byte>(stream.data() + at, n));
            at += n;
            while (auto m = d.next()) out.push_back(std::move(*m));
        }
        return out;
    };
    for (std::size_t max_chunk : {std::size_t{1}, std::size_t{7}, std::size_t{4096}, stream.size()}) {
        const auto msgs = decode(max_chunk);
        REQUIRE(msgs.size() == 4);
        CHECK(msgs[0].cls == "VERSION");
        REQUIRE(msgs[1].cloud);
        CHECK(msgs[1].cloud->payload == payload);
        CHECK(msgs[1].cloud->header.dropped == 4);
        REQUIRE(msgs[2].cloud);  // an empty cloud: a header and no payload
        CHECK(msgs[2].cloud->payload.empty());
        CHECK(msgs[3].cls == "STATUS");
    }
}

TEST_CASE("the stream decoder refuses what is not the protocol", "[protocol][decoder]") {
    const auto fails = [](const std::string& text, MessageDecoder d = MessageDecoder()) {
        d.feed(bytes_of(text));
        try {
            while (d.next()) {
            }
        } catch (const ClientError& e) {
            return e.kind() == ClientError::Kind::protocol;
        }
        return false;
    };
    CHECK(fails("not json\n"));
    CHECK(fails("[1]\n"));
    CHECK(fails("{\"no\":\"class\"}\n"));
    CHECK(fails("{\"class\":\"CLOUD\",\"kind\":\"scan\"}\n"));
    CHECK(fails(std::string(100, 'x'), MessageDecoder(64)));  // a line longer than the limit
    json big = header_for(PointLayout::for_fields(FieldSet::all()), 1000).to_json();
    CHECK(fails(dump_line(big) + "\n", MessageDecoder(1 << 20, 1000)));  // payload over the limit
    CHECK_FALSE(fails("{\"class\":\"FUTURE\",\"x\":1}\n"));  // unknown classes are passed on
    // Deep nesting is refused before nlohmann builds (and later copies) it.
    CHECK(fails("{\"class\":\"FUTURE\",\"x\":" + std::string(100000, '[') + std::string(100000, ']') + "}\n"));
    CHECK_FALSE(fails("{\"class\":\"FUTURE\",\"x\":" + std::string(20, '[') + std::string(20, ']') + "}\n"));
    // A refusal's reason must be read without throwing anything but ClientError.
    CHECK(fails("{\"class\":\"CLOUD\",\"kind\":3}\n"));
}

TEST_CASE("the stream decoder's line limit does not depend on how the bytes arrive", "[protocol][decoder]") {
    constexpr std::size_t cap = 64;
    const std::string head = "{\"class\":\"STATUS\",\"pad\":\"";
    const std::string fits = head + std::string(cap - head.size() - 2, 'p') + "\"}";
    const std::string over = head + std::string(cap - head.size() - 1, 'p') + "\"}";
    REQUIRE(fits.size() == cap);
    REQUIRE(over.size() == cap + 1);
    // Outcome of a line fed in pieces of `chunk` bytes: "ok", "refused" or "none".
    const auto outcome = [](const std::string& line, std::size_t chunk) {
        MessageDecoder d(cap);
        const std::string text = line + "\n";
        try {
            std::string got = "none";
            for (std::size_t at = 0; at < text.size(); at += chunk) {
                d.feed(bytes_of(text.substr(at, chunk)));
                while (auto m = d.next()) got = m->cls == "STATUS" ? "ok" : "other";
            }
            return got;
        } catch (const ClientError& e) {
            return std::string(e.kind() == ClientError::Kind::protocol ? "refused" : "wrong kind");
        }
    };
    for (std::size_t chunk : {std::size_t{1}, std::size_t{7}, cap, cap + 1, cap + 2, std::size_t{4096}}) {
        INFO("chunk " << chunk);
        CHECK(outcome(fits, chunk) == "ok");
        CHECK(outcome(over, chunk) == "refused");
    }
}

TEST_CASE("the stream decoder's memory follows the payload bytes received, not the size declared", "[protocol][decoder]") {
    // A header declaring almost the whole 1 GiB limit, then a few bytes of its payload.
    CloudHeader h = header_for(PointLayout::for_fields(FieldSet::all()), ((std::size_t{1} << 30) - 1) / 28);
    MessageDecoder d;
    const std::size_t before = r2d::test::live_heap_bytes();
    d.feed(bytes_of(dump_line(h.to_json()) + "\n" + std::string(1000, '\x01')));
    CHECK_FALSE(d.next().has_value());
    CHECK(r2d::test::live_heap_bytes() - before < (std::size_t{1} << 20));
}

namespace {

/// Points whose floats are every kind of finite float32 (random bit patterns, both zeros,
/// subnormals, the extremes, values needing all 9 significant digits) and integers at their
/// limits: what an ASCII file with 9 significant digits must still give back bit for bit.
std::vector<Point> hard_points(std::mt19937& rng, std::size_t random_count) {
    using lim = std::numeric_limits<float>;
    const std::vector<float> special = {0.0F,          -0.0F,       lim::denorm_min(), -lim::denorm_min(), lim::min(), lim::max(),
                                        lim::lowest(), 0.1F,        1.0F / 3.0F,       16777216.0F,        -1.17549421e-38F,
                                        3.40282326e38F, 1.00000012F, 123456.789F};
    std::vector<Point> pts;
    for (std::size_t i = 0; i < special.size(); ++i) {
        const float a = special[i];
        const float b = special[(i + 5) % special.size()];
        pts.push_back({a, b, -a, b, a, i % 2 == 0 ? 0U : std::numeric_limits<std::uint32_t>::max(),
                       static_cast<std::uint16_t>(i % 2 == 0 ? 65535 : 0)});
    }
    const auto random_float = [&] {
        for (;;) {
            const float f = std::bit_cast<float>(static_cast<std::uint32_t>(rng()));
            if (std::isfinite(f)) return f;
        }
    };
    for (std::size_t i = 0; i < random_count; ++i)
        pts.push_back({random_float(), random_float(), random_float(), random_float(), random_float(), static_cast<std::uint32_t>(rng()),
                       static_cast<std::uint16_t>(rng())});
    return pts;
}

}  // namespace

// Every format and encoding x several field selections, read back by the independent reader of
// tests/support (which shares no code with cloud_files.cpp): the header is the documented one
// (docs/r2dctl.md, "Files") and every value of every point is the one written, bit for bit.
TEST_CASE("PLY and PCD files, binary and ASCII, read back independently: documented headers, every value exact",
          "[protocol][files]") {
    std::mt19937 rng(5);
    const auto pts = hard_points(rng, 2000);
    namespace cf = r2d::test::cloud_file;
    const std::vector<std::vector<Field>> selections = {
        {Field::x, Field::y, Field::z, Field::intensity, Field::t, Field::scan, Field::beam},
        {Field::x, Field::y, Field::z},
        {Field::z, Field::scan, Field::beam},  // a 4-byte integer between a float and a 2-byte one: no padding
        {Field::beam},
        {Field::intensity, Field::t, Field::beam},
    };
    for (const CloudFileFormat format : {CloudFileFormat::ply, CloudFileFormat::pcd}) {
        for (const bool binary : {true, false}) {
            for (const auto& selection : selections) {
                FieldSet set;
                std::vector<std::string> chosen;
                for (Field f : selection) {
                    set.insert(f);
                    chosen.emplace_back(field_name(f));
                }
                const std::vector<std::string> names = r2d::test::documented_order(chosen);
                std::size_t packed_bytes = 0;  // the documented sizes ("F4", "U2", ...) summed
                for (const auto& d : r2d::test::documented_file_fields)
                    if (std::find(names.begin(), names.end(), d.name) != names.end()) packed_bytes += static_cast<std::size_t>(d.pcd_type[1] - '0');
                for (const std::size_t count : {pts.size(), std::size_t{0}, std::size_t{1}}) {
                    INFO((format == CloudFileFormat::ply ? "PLY " : "PCD ") << (binary ? "binary" : "ASCII") << ", " << names.size()
                                                                            << " fields, " << count << " points");
                    std::ostringstream out;
                    const std::span<const Point> written(pts.data(), count);
                    REQUIRE(write_cloud_file(out, format, binary, written, set));
                    const auto read = cf::read_cloud_file(out.str());
                    if (const auto* e = std::get_if<cf::ReadError>(&read)) FAIL("the reader refused the file: " << e->message());
                    const cf::CloudFile& file = std::get<cf::CloudFile>(read);
                    CHECK(file.format == (format == CloudFileFormat::ply ? cf::Format::ply : cf::Format::pcd));
                    CHECK(r2d::test::check_documented_header(file, binary, names, count) == "");
                    CHECK(r2d::test::compare_points(file.elements.at(0), 0, written) == "");
                    // Packed without padding (unlike the wire's point_step), which the reader has
                    // already required of the body's length; said here for the record.
                    if (binary) CHECK(out.str().size() - file.header_bytes == count * packed_bytes);
                }
            }
        }
    }
}

TEST_CASE("a file whose stream fails reports it", "[protocol][files]") {
    std::ostringstream out;
    out.setstate(std::ios::badbit);
    const std::vector<Point> one(1);
    CHECK_FALSE(write_cloud_file(out, CloudFileFormat::ply, true, one, FieldSet::all()));
}

namespace {

/// A temporary directory, removed with its contents.
class ScratchDir {
public:
    ScratchDir() {
        const char* base = std::getenv("TMPDIR");
        std::string pattern = std::string(base && *base ? base : "/tmp") + "/r2d-client-test-XXXXXX";
        if (!::mkdtemp(pattern.data())) throw std::runtime_error("mkdtemp failed");
        path_ = pattern;
    }
    ScratchDir(const ScratchDir&) = delete;
    ScratchDir& operator=(const ScratchDir&) = delete;
    ~ScratchDir() {
        std::error_code ec;
        std::filesystem::permissions(path_, std::filesystem::perms::owner_all, std::filesystem::perm_options::add, ec);
        std::filesystem::remove_all(path_, ec);
    }
    [[nodiscard]] std::filesystem::path operator/(const std::string& name) const { return path_ / name; }
    /// The names in the directory, sorted: what a writer left behind.
    [[nodiscard]] std::vector<std::string> names() const {
        std::vector<std::string> out;
        for (const auto& e : std::filesystem::directory_iterator(path_)) out.push_back(e.path().filename().string());
        std::sort(out.begin(), out.end());
        return out;
    }

private:
    std::filesystem::path path_;
};

std::string file_bytes(const std::filesystem::path& p) {
    std::ifstream in(p, std::ios::binary);
    return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

CloudFileWriter open_writer(const std::filesystem::path& p, CloudFileFormat format, bool binary, FieldSet fields) {
    auto opened = CloudFileWriter::open(p, format, binary, fields);
    if (!opened) FAIL("open refused: " << opened.error().message);
    return std::move(*opened);
}

}  // namespace

// The streaming writer and write_cloud_file share the header and body code; this holds them to
// the same bytes however the points are cut into appends (empty ones, single points, pieces
// larger than the encoder's 4096-point chunk and than its 1 MiB buffer), and the file is at the
// target path only after finish().
TEST_CASE("CloudFileWriter with many appends writes the bytes of write_cloud_file of the concatenation, in all four formats",
          "[protocol][files]") {
    std::mt19937 rng(11);
    const auto pts = hard_points(rng, 60000);  // 1.5 MB binary with all fields: several flushes
    namespace cf = r2d::test::cloud_file;
    ScratchDir dir;
    FieldSet some;
    some.insert(Field::z);
    some.insert(Field::scan);
    some.insert(Field::beam);
    for (const CloudFileFormat format : {CloudFileFormat::ply, CloudFileFormat::pcd}) {
        for (const bool binary : {true, false}) {
            for (const FieldSet fields : {FieldSet::all(), some}) {
                const std::string name = std::string(format == CloudFileFormat::ply ? "f.ply" : "f.pcd");
                INFO(name << (binary ? " binary" : " ASCII") << ", fields 0x" << std::hex << fields.bits());
                const auto target = dir / name;
                std::filesystem::remove(target);
                CloudFileWriter w = open_writer(target, format, binary, fields);
                std::uniform_int_distribution<std::size_t> piece(0, 9000);
                std::size_t at = 0;
                for (int k = 0; at < pts.size(); ++k) {
                    const std::size_t n = std::min(pts.size() - at, k % 5 == 0 ? static_cast<std::size_t>(k % 3) : piece(rng));
                    REQUIRE(w.append(std::span<const Point>(pts).subspan(at, n)));
                    at += n;
                }
                CHECK(w.points() == pts.size());
                CHECK_FALSE(std::filesystem::exists(target));  // nothing at the target before finish()
                REQUIRE(w.finish());
                std::ostringstream whole;
                REQUIRE(write_cloud_file(whole, format, binary, pts, fields));
                const std::string bytes = file_bytes(target);
                CHECK(bytes.size() == whole.str().size());
                CHECK(bytes == whole.str());
                const auto read = cf::read_cloud_file(bytes);
                if (const auto* e = std::get_if<cf::ReadError>(&read)) FAIL("the reader refused the file: " << e->message());
                CHECK(std::get<cf::CloudFile>(read).elements.at(0).count == pts.size());
                for (const std::string& left : dir.names()) CHECK(left[0] != '.');  // no temporaries left
                CHECK_FALSE(w.append(std::span<const Point>(pts).first(1)));  // finished: refused
                CHECK_FALSE(w.finish());
            }
            // No points at all: a valid empty file, as write_cloud_file writes it.
            const auto empty = dir / (format == CloudFileFormat::ply ? "e.ply" : "e.pcd");
            CloudFileWriter w = open_writer(empty, format, binary, FieldSet::all());
            REQUIRE(w.finish());
            std::ostringstream none;
            REQUIRE(write_cloud_file(none, format, binary, {}, FieldSet::all()));
            CHECK(file_bytes(empty) == none.str());
        }
    }
}

TEST_CASE("CloudFileWriter replaces a file only when finished, and a writer dropped unfinished leaves nothing", "[protocol][files]") {
    ScratchDir dir;
    const auto target = dir / "keep.ply";
    { std::ofstream(target) << "the previous recording\n"; }
    const std::vector<Point> one(3);
    {
        CloudFileWriter w = open_writer(target, CloudFileFormat::ply, true, FieldSet::all());
        REQUIRE(w.append(one));
    }  // destroyed without finish()
    CHECK(file_bytes(target) == "the previous recording\n");
    CHECK(dir.names() == std::vector<std::string>{"keep.ply"});

    CloudFileWriter w = open_writer(target, CloudFileFormat::ply, true, FieldSet::all());
    REQUIRE(w.append(one));
    CHECK(file_bytes(target) == "the previous recording\n");
    REQUIRE(w.finish());
    std::ostringstream want;
    REQUIRE(write_cloud_file(want, CloudFileFormat::ply, true, one, FieldSet::all()));
    CHECK(file_bytes(target) == want.str());
    CHECK(dir.names() == std::vector<std::string>{"keep.ply"});
    // An ordinary new file's permissions (0666 less the umask), not a temporary's 0600.
    const mode_t mask = ::umask(022);
    ::umask(mask);
    const auto perms = std::filesystem::status(target).permissions();
    CHECK(static_cast<mode_t>(perms) == (0666 & ~mask));
}

TEST_CASE("CloudFileWriter errors name the path and the reason, and leave no file and no temporary", "[protocol][files]") {
    ScratchDir dir;
    const auto refused = [](const std::filesystem::path& p) {
        auto opened = CloudFileWriter::open(p, CloudFileFormat::pcd, false, FieldSet::all());
        return opened ? std::string() : opened.error().message;
    };
    std::string e = refused(dir / "missing" / "x.pcd");
    CHECK(e.find((dir / "missing" / "x.pcd").string()) != std::string::npos);
    CHECK(e.find(std::strerror(ENOENT)) != std::string::npos);
    { std::ofstream(dir / "plain") << "x"; }
    e = refused(dir / "plain" / "x.pcd");
    CHECK(e.find(std::strerror(ENOTDIR)) != std::string::npos);
    std::filesystem::create_directory(dir / "d.pcd");
    e = refused(dir / "d.pcd");
    CHECK(e.find(std::strerror(EISDIR)) != std::string::npos);
    CHECK(dir.names() == std::vector<std::string>{"d.pcd", "plain"});
    if (::geteuid() != 0) {  // root writes into a read-only directory all the same
        std::filesystem::create_directory(dir / "ro");
        std::filesystem::permissions(dir / "ro", std::filesystem::perms::owner_read | std::filesystem::perms::owner_exec);
        e = refused(dir / "ro" / "x.pcd");
        CHECK(e.find(std::strerror(EACCES)) != std::string::npos);
        std::filesystem::permissions(dir / "ro", std::filesystem::perms::owner_all);
        std::filesystem::remove(dir / "ro");
    }

    // The target turns into a non-empty directory while recording: finish() fails at the rename,
    // names the path, and the finished temporary is removed.
    const auto late = dir / "late.pcd";
    CloudFileWriter w = open_writer(late, CloudFileFormat::pcd, true, FieldSet::all());
    REQUIRE(w.append(std::vector<Point>(10)));
    std::filesystem::create_directory(late);
    { std::ofstream(late / "inside") << "x"; }
    const auto failed = w.finish();
    REQUIRE_FALSE(failed);
    CHECK(failed.error().message.find(late.string()) != std::string::npos);
    CHECK(failed.error().message.find("rename") != std::string::npos);
    CHECK(dir.names() == std::vector<std::string>{"d.pcd", "late.pcd", "plain"});
    CHECK(std::filesystem::is_directory(late));
    const auto again = w.finish();  // the error repeats
    REQUIRE_FALSE(again);
    CHECK(again.error() == failed.error());
    const auto appended = w.append(std::vector<Point>(1));
    REQUIRE_FALSE(appended);
    CHECK(appended.error() == failed.error());
}
