// The simulated UTM-30LX against the reference's exact replies and §10 requirements 1-20.
#include "sim_test_util.hpp"

#include "r2d/scip/decoder.hpp"
#include "r2d/scip/encoding.hpp"

#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <numbers>

using namespace r2d::sim;
using namespace r2d::sim::test;
using r2d::scip::checksum;

namespace {

constexpr std::uint32_t kCaptureTimerMs = 4821456;  // 0x4991D0, "BI7@" in 4 characters

/// The reference's worked frames need ranges 1234, 1240 and "no return" on steps 540-542 and
/// intensities 5000 and 4990 on 540-541: a wall at x = 1.234 m in front of the sensor, a box
/// face 1.240 m away for step 541 and a black floor for step 542.
struct WorkedFrameScene {
    static constexpr double wall_refl = 0.9;
    static double gain() { return 5000.0 * 1.234 * 1.234 / wall_refl; }
    static double box_refl() { return 4990.0 * 1.24 * 1.24 / gain(); }

    static DeviceConfig config() {
        DeviceConfig c = exact_config();
        c.timing.timer_start_ms = kCaptureTimerMs - 25;  // scan 1 starts at 25 ms
        c.range.intensity_gain = gain();
        c.range.intensity_max = 16000;
        return c;
    }
    static Scene scene() {
        Room room;
        room.min_xy_m = {-3.0, -4.0};
        room.max_xy_m = {1.234, 4.0};
        room.wall_reflectivity = wall_refl;
        room.floor_reflectivity = 0.0;
        Box box;
        box.min_m = {-1.0, -3.0, 0.0};
        box.max_m = {1.0, -2.0, 2.0};
        box.reflectivity = box_refl();
        return Scene(room, {box});
    }
    static std::shared_ptr<ScriptedPose> poses() {
        const double step_ns = 25e6 / 1440.0;
        auto p = std::make_shared<ScriptedPose>(level_pose(), 25 * kMs, step_ns);
        // Step 541 fires at +0.25 deg: yaw -90.25 sends it along -y onto the box face y = -2.
        p->set(541, Pose::from_rpy_deg({0.0, -0.76, 1.0}, {0.0, 0.0, -90.25}));
        // Step 542 pitched down onto the black floor: no return.
        p->set(542, Pose::from_rpy_deg({0.0, 0.0, 1.0}, {0.0, 80.0, 0.0}));
        return p;
    }
};

}  // namespace

TEST_CASE("VV, PP and II reproduce the capture byte for byte", "[sim][device]") {
    DeviceConfig c = exact_config();
    c.timing.timer_start_ms = kCaptureTimerMs;
    Harness h(c);
    REQUIRE(h.send("BM\n", 0.6) == "BM\n00P\n\n");
    h.now = 0;  // II at the instant the timer reads 0x4991D0
    Harness h2(c);
    h2.device.receive("BM\n", 0);
    h2.device.receive("VV\nPP\nII\nBM\n", 0);
    const std::string out = h2.run(5);
    CHECK(out ==
          "BM\n00P\n\n"
          "VV\n00P\nVEND:Hokuyo Automatic Co.,Ltd.;[\nPROD:SOKUIKI Sensor TOP-URG UTM-30LX;P\n"
          "FIRM:P.1.05(17/Apr./2009);M\nPROT:SCIP 2.0;N\nSERI:00903971;:\n\n"
          "PP\n00P\nMODL:UTM-30LX(Hokuyo Automatic Co.,Ltd.);U\nDMIN:23;7\nDMAX:60000;J\nARES:1440;^\n"
          "AMIN:0;?\nAMAX:1080;Z\nAFRT:540;0\nSCAN:2400;U\n\n"
          "II\n00P\nMODL:UTM-30LX(Hokuyo Automatic Co.,Ltd.);U\nLASR:ON;9\n"
          "SCSP:Initial(2400[rpm])<-Default setting by user;1\nMESM:CLASSIC;^\nSBPS:USB Full Speed;P\n"
          "TIME:4991D0;d\nSTAT:Sensor works well.;8\n\n"
          "BM\n02R\n\n");
}

TEST_CASE("II follows the laser and the timer", "[sim][device]") {
    Harness h;
    std::string ii = h.send("II\n");
    CHECK(ii.find("LASR:OFF;") != std::string::npos);
    CHECK(split_lines(ii).size() == 2 + 7 + 1);  // echo, status, 7 lines, empty line
    h.send("BM\n");
    h.run(200);
    ii = h.send("II\n");
    CHECK(ii.find("LASR:ON;9\n") != std::string::npos);
    // 6 upper-case hex digits of the timer at the request (about 206 ms = 0000CE).
    const auto pos = ii.find("TIME:");
    REQUIRE(pos != std::string::npos);
    const std::string hex = ii.substr(pos + 5, 6);
    CHECK(std::stoul(hex, nullptr, 16) == h.device.timer_ms(h.now - 5 * kMs));
    for (const char ch : hex) CHECK((std::isdigit(static_cast<unsigned char>(ch)) || (ch >= 'A' && ch <= 'F')));
}

TEST_CASE("simple commands and every error status, byte for byte", "[sim][device]") {
    struct Row {
        const char* request;
        const char* reply;
    };
    // Each row runs on a fresh device (laser off, not in TM mode) unless noted.
    const Row rows[] = {
        {"BM", "BM\n00P\n\n"},
        {"QT", "QT\n00P\n\n"},
        {"RS", "RS\n00P\n\n"},
        {"SCIP2.0", "SCIP2.0\n00P\n\n"},
        {"SS115200", "SS115200\n00P\n\n"},
        {"SS057600", "SS057600\n00P\n\n"},
        {"SS750000", "SS750000\n00P\n\n"},
        {"SS11520x", "SS11520x\n01Q\n\n"},
        {"SS123456", "SS123456\n02R\n\n"},
        {"CR00", "CR00\n04T\n\n"},
        {"CR99", "CR99\n04T\n\n"},
        {"CRx1", "CRx1\n01Q\n\n"},
        {"HS0", "HS0\n00P\n\n"},
        {"HS1", "HS1\n00P\n\n"},
        {"HS2", "HS2\n01Q\n\n"},
        {"TM1", "TM1\n04T\n\n"},
        {"TM2", "TM2\n03S\n\n"},
        {"TM0", "TM0\n00P\n\n"},
        {"TM7", "TM7\n01Q\n\n"},
        {"RB", "RB\n0Ee\n\n"},
        {"%SL", "%SL\n0Ee\n\n"},
        {"%ST", "%ST\n0Ee\n\n"},
        {"$IP", "$IP\n0Ee\n\n"},
        {"ND0000108001000", "ND0000108001000\n0Ee\n\n"},
        {"NE0000108001000", "NE0000108001000\n0Ee\n\n"},
        {"HD0000108001", "HD0000108001\n0Ee\n\n"},
        {"HE0000108001", "HE0000108001\n0Ee\n\n"},
        {"DB02", "DB02\n0Ee\n\n"},
        {"RT", "RT\n0Ee\n\n"},
        {"XY", "XY\n0Ee\n\n"},
        {"VVX", "VVX\n0Dd\n\n"},
        {"MD00001080", "MD00001080\n0Cc\n\n"},
        {"BM;tag", "BM;tag\n00P\n\n"},
        {"QT;A.b_c+d@e f09", "QT;A.b_c+d@e f09\n00P\n\n"},
        {"BM;12345678901234567", "BM;12345678901234567\n0Gg\n\n"},
        {"BM;bad*tag", "BM;bad*tag\n0Hh\n\n"},
        {"BM;a;b", "BM;a;b\n0Hh\n\n"},
        {"MDx000108001000", "MDx000108001000\n01Q\n\n"},
        {"MD0000x08001000", "MD0000x08001000\n02R\n\n"},
        {"MD00001080x1000", "MD00001080x1000\n03S\n\n"},
        {"MD0000108101000", "MD0000108101000\n04T\n\n"},
        {"MD0100005001000", "MD0100005001000\n05U\n\n"},
        {"MD0000108000x00", "MD0000108000x00\n06V\n\n"},
        {"MD00001080010x0", "MD00001080010x0\n07W\n\n"},
        {"ME0000108101000", "ME0000108101000\n04T\n\n"},
        {"MS0000x08001000", "MS0000x08001000\n02R\n\n"},
        {"GDx00010800", "GDx00010800\n0Cc\n\n"},
        {"GDx00010800101", "GDx00010800101\n0Dd\n\n"},
        {"GDx000108001", "GDx000108001\n01Q\n\n"},
        {"GD0000x08001", "GD0000x08001\n02R\n\n"},
        {"GD00001080x1", "GD00001080x1\n03S\n\n"},
        {"GD0000108101", "GD0000108101\n04T\n\n"},
        {"GD0100005001", "GD0100005001\n05U\n\n"},
        {"GD0000108001", "GD0000108001\n10Q\n\n"},
        {"GS0000108001", "GS0000108001\n10Q\n\n"},
        {"GE0000108001", "GE0000108001\n10Q\n\n"},
    };
    for (const Row& r : rows) {
        INFO(r.request);
        Harness h;
        CHECK(h.send(std::string(r.request) + "\n") == r.reply);
    }
}

TEST_CASE("status lines match the reference's table (§2.3)", "[sim][device]") {
    const std::pair<const char*, const char*> table[] = {
        {"00", "00P"}, {"99", "99b"}, {"01", "01Q"}, {"02", "02R"}, {"03", "03S"}, {"04", "04T"},
        {"05", "05U"}, {"06", "06V"}, {"07", "07W"}, {"10", "10Q"}, {"98", "98a"}, {"0A", "0Aa"},
        {"0B", "0Bb"}, {"0C", "0Cc"}, {"0D", "0Dd"}, {"0E", "0Ee"}, {"0F", "0Ff"}, {"0G", "0Gg"},
        {"0H", "0Hh"}};
    for (const auto& [code, line] : table) {
        INFO(code);
        DeviceConfig c = exact_config();
        c.protocol.scip20_status = r2d::scip::Status::of(code[0], code[1]);
        Harness h(c);
        CHECK(h.send("SCIP2.0\n") == std::string("SCIP2.0\n") + line + "\n\n");
    }
}

TEST_CASE("terminators LF, CR and CR LF, several requests per read, empty lines ignored", "[sim][device]") {
    Harness h;
    CHECK(h.send("\n\n\r\n") == "");
    CHECK(h.send("BM\rQT\r\nSCIP2.0\n\nVV") == "BM\n00P\n\nQT\n00P\n\nSCIP2.0\n00P\n\n");
    // The unterminated VV waits for its terminator, here split across reads.
    CHECK(h.send("\r").substr(0, 7) == "VV\n00P\n");
    CHECK(h.send("\nBM\n") == "BM\n00P\n\n");
}

TEST_CASE("byte-at-a-time input gives the same bytes as one read", "[sim][device]") {
    const std::string requests = "BM\nVV\rPP\r\nII\nMD0000001001002;x\nTM0\nTM1\nTM2\n";
    Harness a, b;
    a.device.receive(requests, 0);
    const std::string whole = a.run(200);
    for (const char ch : requests) b.device.receive(std::string_view(&ch, 1), 0);
    CHECK(b.run(200) == whole);
    CHECK(whole.find('\r') == std::string::npos);  // LF only
}

TEST_CASE("every reply is one chunk", "[sim][device]") {
    Harness h;
    h.device.receive("VV\nPP\nII\nBM\nTM0\nTM1\nTM2\nGD0000108001\nMD0000108001002\n", 0);
    const auto chunks = h.chunks(200);
    REQUIRE(chunks.size() == 11);  // 7 replies + GD + MD ack + 2 MD data blocks
    for (const auto& c : chunks) {
        INFO(c.bytes);
        CHECK(c.bytes.size() >= 3);
        CHECK(c.bytes.substr(c.bytes.size() - 2) == "\n\n");
        CHECK(c.bytes.find("\n\n") == c.bytes.size() - 2);
    }
}

TEST_CASE("the reference's worked frames (§3.2), byte for byte", "[sim][device]") {
    SECTION("GD") {
        Harness h(WorkedFrameScene::config(), WorkedFrameScene::scene(), WorkedFrameScene::poses());
        h.device.receive("BM\nGD0540054001\n", 0);
        CHECK(h.run(60) == "BM\n00P\n\nGD0540054001\n00P\nBI7@2\n0CBe\n\n");
    }
    SECTION("MD") {
        Harness h(WorkedFrameScene::config(), WorkedFrameScene::scene(), WorkedFrameScene::poses());
        h.device.receive("MD0540054201001\n", 0);
        CHECK(h.run(100) == "MD0540054201001\n00P\n\nMD0540054201000\n99b\nBI7@2\n0CB0CH0011\n\n");
        CHECK_FALSE(h.device.laser_on());
    }
    SECTION("ME") {
        Harness h(WorkedFrameScene::config(), WorkedFrameScene::scene(), WorkedFrameScene::poses());
        h.device.receive("ME0540054101001\n", 0);
        CHECK(h.run(100) == "ME0540054101001\n00P\n\nME0540054101000\n99b\nBI7@2\n0CB1>80CH1=nc\n\n");
    }
    SECTION("TM1") {
        DeviceConfig c = exact_config();
        c.timing.timer_start_ms = kCaptureTimerMs;
        Harness h(c);
        h.device.receive("TM0\nTM1\n", 0);
        const auto chunks = h.chunks(5);
        REQUIRE(chunks.size() == 2);
        CHECK(chunks[1].bytes == "TM1\n00P\nBI7@2\n\n");
        CHECK(chunks[1].bytes.size() == 15);
    }
}

TEST_CASE("TM adjust mode refuses other commands and keeps the laser off", "[sim][device]") {
    Harness h;
    CHECK(h.send("BM\nTM0\n") == "BM\n00P\n\nTM0\n00P\n\n");
    CHECK_FALSE(h.device.laser_on());
    CHECK(h.send("TM0\n") == "TM0\n02R\n\n");
    for (const char* cmd : {"BM", "QT", "VV", "PP", "II", "MD0000108001000", "GD0000108001", "RS", "SS115200"}) {
        INFO(cmd);
        CHECK(h.send(std::string(cmd) + "\n") == std::string(cmd) + "\n0Ee\n\n");
    }
    const std::string tm1 = h.send("TM1\n");
    REQUIRE(tm1.size() == 15);
    CHECK(tm1.substr(0, 8) == "TM1\n00P\n");
    CHECK(tm1[12] == checksum(tm1.substr(8, 4)));
    CHECK(h.send("TM2\n") == "TM2\n00P\n\n");
    CHECK(h.send("TM2\n") == "TM2\n03S\n\n");
    CHECK(h.send("BM\n") == "BM\n00P\n\n");
}

namespace {

struct Block {
    std::string echo;
    std::string status;
    std::uint32_t stamp = 0;
    std::vector<std::uint32_t> ranges;
    std::vector<std::uint32_t> intensities;
};

/// Decodes with the project's codec, so the frames are checked by an independent reader too.
std::vector<r2d::scip::Reply> decode_all(const std::string& bytes, std::size_t* errors = nullptr) {
    struct Sink {
        std::vector<r2d::scip::Reply> replies;
        std::size_t errors = 0;
        void on_reply(const r2d::scip::Reply& r) { replies.push_back(r); }
        void on_error(const r2d::scip::DecodeError&) { ++errors; }
    } sink;
    r2d::scip::Decoder dec;
    dec.feed_all(bytes, sink);
    if (errors) *errors = sink.errors;
    return sink.replies;
}

}  // namespace

TEST_CASE("MD streams N scans with remaining counts, then the laser goes off", "[sim][device]") {
    Harness h;
    h.device.receive("MD0000108001003;t1\n", 0);
    const auto chunks = h.chunks(200);
    REQUIRE(chunks.size() == 4);
    CHECK(chunks[0].bytes == "MD0000108001003;t1\n00P\n\n");
    std::uint32_t last_stamp = 0;
    const char* echoes[] = {"MD0000108001002;t1", "MD0000108001001;t1", "MD0000108001000;t1"};
    for (int i = 0; i < 3; ++i) {
        const auto& c = chunks[static_cast<std::size_t>(i + 1)];
        const auto lines = split_lines(c.bytes);
        CHECK(lines[0] == echoes[i]);
        CHECK(lines[1] == "99b");
        // 1081 3-character values: 50 lines of 64 + one of 43, each with checksum.
        REQUIRE(lines.size() == 2 + 1 + 51 + 1);
        for (std::size_t l = 3; l < 53; ++l) CHECK(lines[l].size() == 65);
        CHECK(lines[53].size() == 44);
        CHECK(lines[54].empty());
        for (std::size_t l = 2; l < 54; ++l) CHECK(lines[l].back() == checksum(lines[l].substr(0, lines[l].size() - 1)));
        REQUIRE(c.scan);
        CHECK(c.scan->ranges_mm.size() == 1081);
        if (i > 0) CHECK(c.scan->timestamp_ms == last_stamp + 25);
        last_stamp = c.scan->timestamp_ms;
        // Sent 18.75 ms after step 0 of its scan.
        CHECK(c.emit_ns - c.scan->step0_ns == 18'750'000);
    }
    CHECK_FALSE(h.device.laser_on());
    CHECK_FALSE(h.device.streaming());
    CHECK(h.send("II\n").find("LASR:OFF") != std::string::npos);
    // The codec reads every block.
    std::string all;
    for (const auto& c : chunks) all += c.bytes;
    std::size_t errors = 0;
    const auto replies = decode_all(all, &errors);
    CHECK(errors == 0);
    REQUIRE(replies.size() == 4);
    CHECK(replies[3].scan.count == 0);
    CHECK(replies[3].ranges_mm == chunks[3].scan->ranges_mm);
}

TEST_CASE("ME over all steps: 101 full lines and one of 22", "[sim][device]") {
    Harness h;
    h.device.receive("ME0000108001101\n", 0);
    const auto chunks = h.chunks(200);
    REQUIRE(chunks.size() == 2);
    CHECK(chunks[0].bytes == "ME0000108001101\n00P\n\n");
    const auto lines = split_lines(chunks[1].bytes);
    CHECK(lines[0] == "ME0000108001100");
    REQUIRE(lines.size() == 3 + 102 + 1);
    CHECK(lines[103].size() == 65);
    CHECK(lines[104].size() == 23);
    REQUIRE(chunks[1].scan);
    CHECK(chunks[1].scan->intensities.size() == 1081);
    for (const auto v : chunks[1].scan->intensities) {
        CHECK(v >= 100);
        CHECK(v <= 16000);
    }
}

TEST_CASE("a data length that is a multiple of 64 ends with the empty line directly", "[sim][device]") {
    Harness h;
    h.device.receive("MD0000006301001\n", 0);  // 64 values x 3 characters = 3 full lines
    const auto chunks = h.chunks(100);
    REQUIRE(chunks.size() == 2);
    const auto lines = split_lines(chunks[1].bytes);
    REQUIRE(lines.size() == 3 + 3 + 1);
    CHECK(lines[5].size() == 65);
    CHECK(lines[6].empty());
}

TEST_CASE("unlimited streaming keeps count 00 until QT, QT finishes the block in flight", "[sim][device]") {
    Harness h;
    h.device.receive("MD0000108001000\n", 0);
    auto chunks = h.chunks(110);  // scans at 25, 50, 75, 100 ms: three sent by 110 ms
    REQUIRE(chunks.size() == 4);
    for (std::size_t i = 1; i < chunks.size(); ++i) CHECK(split_lines(chunks[i].bytes)[0] == "MD0000108001000");
    // At 110 ms the scan of 100 ms is under way: its block arrives first, then the QT reply.
    h.device.receive("QT\n", h.now);
    chunks = h.chunks(100);
    REQUIRE(chunks.size() == 2);
    CHECK(chunks[0].kind == ChunkKind::scan);
    CHECK(chunks[1].bytes == "QT\n00P\n\n");
    CHECK_FALSE(h.device.laser_on());
    CHECK(h.send("QT\n") == "QT\n00P\n\n");  // repeated QT answered the same way
    CHECK(h.send("QT\n") == "QT\n00P\n\n");
}

TEST_CASE("a second MD while streaming gets the repeated-command status", "[sim][device]") {
    Harness h;
    h.device.receive("MD0000108001000\n", 0);
    h.run(30);
    CHECK(h.send("MD0000108001000\n", 1).find("MD0000108001000\n0Bb\n\n") != std::string::npos);
    CHECK(h.device.streaming());
}

TEST_CASE("interval skips scans", "[sim][device]") {
    Harness h;
    h.device.receive("MD0000010001203\n", 0);
    const auto chunks = h.chunks(300);
    REQUIRE(chunks.size() == 4);
    CHECK(chunks[2].scan->timestamp_ms - chunks[1].scan->timestamp_ms == 75);
    CHECK(chunks[3].scan->timestamp_ms - chunks[2].scan->timestamp_ms == 75);
}

TEST_CASE("a cluster reports the minimum valid value of its steps", "[sim][device]") {
    // Sensor near a corner so that ranges vary along the scan; one beam into a black box
    // gives an error code that the cluster minimum must skip.
    Room room;
    Box black{{2.0, -0.05, 0.0}, {2.5, 0.05, 2.0}, 0.0};
    const auto pose = std::make_shared<StaticPose>(Pose::from_rpy_deg({1.0, 1.0, 1.0}, {0, 0, 10}));
    Harness one(exact_config(), Scene(room, {black}), pose);
    Harness clustered(exact_config(), Scene(room, {black}), pose);
    one.device.receive("MD0000108001001\n", 0);
    clustered.device.receive("MD0000108007001\n", 0);
    const auto a = one.chunks(100);
    const auto b = clustered.chunks(100);
    REQUIRE(a.size() == 2);
    REQUIRE(b.size() == 2);
    const auto& fine = a[1].scan->ranges_mm;
    const auto& coarse = b[1].scan->ranges_mm;
    REQUIRE(coarse.size() == (1081 + 6) / 7);  // ceil
    bool saw_error_code = false;
    for (std::size_t g = 0; g < coarse.size(); ++g) {
        std::uint32_t want = 0;
        bool any_valid = false;
        for (std::size_t j = g * 7; j < std::min<std::size_t>(fine.size(), g * 7 + 7); ++j) {
            if (fine[j] < 23) {
                saw_error_code = true;
                continue;
            }
            want = any_valid ? std::min(want, fine[j]) : fine[j];
            any_valid = true;
        }
        INFO("cluster " << g);
        if (any_valid) CHECK(coarse[g] == want);
    }
    CHECK(saw_error_code);
    CHECK(split_lines(b[1].bytes)[0] == "MD0000108007000");
}

TEST_CASE("cluster 00 behaves like 01, floor rule drops the partial cluster", "[sim][device]") {
    Harness h;
    h.device.receive("MD0000000900001\n", 0);
    auto chunks = h.chunks(100);
    REQUIRE(chunks.size() == 2);
    CHECK(chunks[1].scan->ranges_mm.size() == 10);
    DeviceConfig c = exact_config();
    c.protocol.cluster_floor = true;
    Harness f(c);
    f.device.receive("MD0000000903001\n", 0);
    chunks = f.chunks(100);
    REQUIRE(chunks.size() == 2);
    CHECK(chunks[1].scan->ranges_mm.size() == 3);
    Harness ceil_h;
    ceil_h.device.receive("MD0000000903001\n", 0);
    chunks = ceil_h.chunks(100);
    CHECK(chunks[1].scan->ranges_mm.size() == 4);
}

TEST_CASE("GD needs the laser and returns one 00 block with a timestamp", "[sim][device]") {
    Harness h;
    CHECK(h.send("GD0000108001\n") == "GD0000108001\n10Q\n\n");
    h.send("BM\n");
    h.device.receive("GD0000108003;q\n", h.now);
    const auto chunks = h.chunks(60);
    REQUIRE(chunks.size() == 1);
    const auto lines = split_lines(chunks[0].bytes);
    CHECK(lines[0] == "GD0000108003;q");
    CHECK(lines[1] == "00P");
    CHECK(lines[2].size() == 5);
    CHECK(chunks[0].scan->ranges_mm.size() == 361);
    CHECK(h.device.laser_on());  // a single scan leaves the laser on
}

TEST_CASE("GS/MS send 2-character values, saturated at 4095", "[sim][device]") {
    Harness h;  // the default room: every range above 1 m, several above 4.095 m
    h.device.receive("MS0000108001001\n", 0);
    const auto chunks = h.chunks(100);
    REQUIRE(chunks.size() == 2);
    const auto replies = decode_all(chunks[0].bytes + chunks[1].bytes);
    REQUIRE(replies.size() == 2);
    const auto& sent = chunks[1].scan->ranges_mm;
    REQUIRE(replies[1].ranges_mm.size() == sent.size());
    bool saturated = false;
    for (std::size_t i = 0; i < sent.size(); ++i) {
        CHECK(replies[1].ranges_mm[i] == std::min<std::uint32_t>(sent[i], 4095));
        saturated = saturated || sent[i] > 4095;
    }
    CHECK(saturated);
}

TEST_CASE("the timer advances, wraps at 2^24, never repeats a scan stamp, and RS resets it", "[sim][device]") {
    DeviceConfig c = exact_config();
    c.timing.timer_start_ms = (1u << 24) - 60;
    Harness h(c);
    h.device.receive("MD0000000100006\n", 0);
    const auto chunks = h.chunks(250);
    REQUIRE(chunks.size() == 7);
    std::vector<std::uint32_t> stamps;
    for (std::size_t i = 1; i < chunks.size(); ++i) stamps.push_back(chunks[i].scan->timestamp_ms);
    CHECK(stamps == std::vector<std::uint32_t>{(1u << 24) - 35, (1u << 24) - 10, 15, 40, 65, 90});
    r2d::scip::TimestampExtender ext;
    std::uint64_t prev = 0;
    for (const auto s : stamps) {
        const auto e = ext.extend(s);
        CHECK(e > prev);
        prev = e;
    }
    CHECK(h.send("RS\n") == "RS\n00P\n\n");
    CHECK(h.device.timer_ms(h.now) == 5);  // 5 ms after the RS at the previous h.now
    h.device.receive("BM\nGD0000000101\n", h.now);
    const auto gd = h.chunks(60);
    REQUIRE(gd.size() == 2);
    CHECK(gd[1].scan->timestamp_ms < 100);
}

TEST_CASE("the clock gain makes the sensor timer run fast", "[sim][device]") {
    DeviceConfig c = exact_config();
    c.timing.clock_gain = 1.00005;
    Harness h(c);
    CHECK(h.device.timer_ms(1000 * kMs) == 1000);
    CHECK(h.device.timer_ms(100'000 * kMs) == 100'005);
}

TEST_CASE("the timestamp can mark the sensor rear, 3.125 ms before step 0", "[sim][device]") {
    DeviceConfig c = exact_config();
    c.timing.timer_start_ms = 1000;
    c.timing.timestamp_reference = TimestampReference::rear;
    Harness h(c);
    h.device.receive("MD0000000100001\n", 0);
    const auto chunks = h.chunks(100);
    REQUIRE(chunks.size() == 2);
    // step 0 at 25 ms: the rear is at 21.875 ms.
    CHECK(chunks[1].scan->timestamp_ms == 1021);
    CHECK(h.device.geometry().rear_time_offset_s() == Approx(-3.125e-3));
}

namespace {
/// The default clock gain (a fast crystal), on the scan clock `clock`.
DeviceConfig scan_clock_config(ScanClock clock, double phase_ms = 0.5) {
    DeviceConfig c = exact_config();
    c.timing.clock_gain = Timing{}.clock_gain;
    c.timing.scan_clock = clock;
    c.timing.scan_timer_phase_ms = phase_ms;
    return c;
}
/// The records of the next `scans` blocks of a two-step MD stream started now.
std::vector<ScanRecord> stream_records(Harness& h, std::size_t scans) {
    h.device.receive("MD0000000100000\n", h.now);
    std::vector<ScanRecord> records;
    while (records.size() < scans) {
        const auto next = h.device.next_event_ns();
        REQUIRE(next);
        h.now = std::max(h.now, *next);
        for (auto& chunk : h.device.poll(h.now))
            if (chunk.scan) records.push_back(std::move(*chunk.scan));
    }
    records.resize(scans);
    return records;
}
/// Successive raw stamp differences, ms (mod 2^24).
std::vector<std::uint32_t> stamp_steps_ms(const std::vector<ScanRecord>& records) {
    std::vector<std::uint32_t> steps;
    for (std::size_t i = 1; i < records.size(); ++i)
        steps.push_back((records[i].timestamp_ms - records[i - 1].timestamp_ms) % r2d::scip::kTimestampModulus);
    return steps;
}
}  // namespace

TEST_CASE("on the true clock (the default), a fast timer's stamps step 25 ms and now and then 26", "[sim][device]") {
    REQUIRE(Timing{}.scan_clock == ScanClock::true_time);
    Harness h(scan_clock_config(Timing{}.scan_clock));
    const auto steps = stamp_steps_ms(stream_records(h, 2000));
    const auto count = [&](std::uint32_t ms) { return std::count(steps.begin(), steps.end(), ms); };
    CHECK(count(26) >= 1);  // 50 s at 50 ppm: the timer gains 2.5 ms
    CHECK(count(25) + count(26) == static_cast<std::ptrdiff_t>(steps.size()));
}

TEST_CASE("on the timer's crystal, stamps step exactly 25 ms with step 0 at the configured phase", "[sim][device]") {
    for (const double phase_ms : {0.5, 0.0, 0.25, 0.999}) {
        CAPTURE(phase_ms);
        const DeviceConfig c = scan_clock_config(ScanClock::timer, phase_ms);
        Harness h(c);
        const auto records = stream_records(h, 2000);
        const auto steps = stamp_steps_ms(records);
        CHECK(std::all_of(steps.begin(), steps.end(), [](std::uint32_t ms) { return ms == 25; }));
        const double true_period_ns = 25e6 / c.timing.clock_gain;
        for (std::size_t i = 0; i < records.size(); ++i) {
            // Powered up at 0 with the timer at 0, never reset: the timer formula read at step 0.
            const double timer_at_step0_ms = static_cast<double>(records[i].step0_ns) * c.timing.clock_gain / 1e6;
            const double whole_ms = std::floor(timer_at_step0_ms);
            CHECK(records[i].timestamp_ms == static_cast<std::uint32_t>(whole_ms));
            CHECK(timer_at_step0_ms - whole_ms == Approx(phase_ms).margin(2e-6));
            if (i == 0) continue;
            CHECK(std::abs(static_cast<double>(records[i].step0_ns - records[i - 1].step0_ns) - true_period_ns) <= 1.0);
        }
    }
}

TEST_CASE("on the timer's crystal, RS resets the timer's value but the motor's grid stays", "[sim][device]") {
    Harness h(scan_clock_config(ScanClock::timer));
    const std::int64_t scan_1000_ns = h.device.scan_start_ns(1000);
    h.now = 1234 * kMs + 300'000;  // a reset in the middle of a millisecond
    CHECK(h.send("RS\n") == "RS\n00P\n\n");
    CHECK(h.device.scan_start_ns(1000) == scan_1000_ns);
    const auto steps = stamp_steps_ms(stream_records(h, 200));
    CHECK(std::all_of(steps.begin(), steps.end(), [](std::uint32_t ms) { return ms == 25; }));
}

TEST_CASE("on the timer's crystal, scan-grid replies and the stream's first scan are on that grid", "[sim][device]") {
    DeviceConfig c = scan_clock_config(ScanClock::timer);
    c.timing.reply_timing = ReplyTiming::scan_grid;
    Harness h(c);
    h.now = 40'000 * kMs;  // the timer has gained 2 ms: the true clock's grid is 1.5 ms later
    h.device.receive("MD0000000100001\n", h.now);
    const auto chunks = h.chunks(60);
    REQUIRE(chunks.size() == 2);
    std::int64_t k = 0;
    while (h.device.scan_start_ns(k) < 40'000 * kMs + 500'000) ++k;  // reply_delay_ms 0.5
    CHECK(chunks[0].emit_ns == h.device.scan_start_ns(k));
    CHECK(chunks[1].scan->step0_ns == h.device.scan_start_ns(k));
    CHECK(std::abs(static_cast<double>(chunks[1].scan->step0_ns) - (1601 * 25 + 0.5) * 1e6 / c.timing.clock_gain) <= 1.0);
}

TEST_CASE("one scan every scan period, 25.05 ms when configured", "[sim][device]") {
    DeviceConfig c = exact_config();
    c.timing.scan_period_ms = 25.05;
    Harness h(c);
    h.device.receive("MD0000000100021\n", 0);
    const auto chunks = h.chunks(600);
    REQUIRE(chunks.size() == 22);
    const std::int64_t span = chunks[21].scan->step0_ns - chunks[1].scan->step0_ns;
    CHECK(std::abs(span - static_cast<std::int64_t>(20 * 25.05e6)) <= 1);
}

TEST_CASE("reply delay with jitter stays within 0.5 +- 0.4 ms and keeps order", "[sim][device]") {
    DeviceConfig c;
    Harness h(c);
    std::int64_t t = 0;
    for (int i = 0; i < 50; ++i) {
        t += 7 * kMs;
        h.device.receive("VV\n", t);
        h.now = t;
        const auto chunks = h.chunks(3);
        REQUIRE(chunks.size() == 1);
        const auto delay = chunks[0].emit_ns - t;
        CHECK(delay >= 100'000);
        CHECK(delay <= 900'000);
    }
}

namespace {
DeviceConfig grid_config(double reply_delay_ms) {
    DeviceConfig c = exact_config();
    c.timing.reply_timing = ReplyTiming::scan_grid;
    c.timing.reply_delay_ms = reply_delay_ms;
    return c;
}
/// Polls until the first output chunk; its emission instant.
std::int64_t first_emit_ns(Harness& h, double within_ms) {
    const auto chunks = h.chunks(within_ms);
    REQUIRE(!chunks.empty());
    return chunks.front().emit_ns;
}
}  // namespace

TEST_CASE("scan-grid replies go out on the first scan boundary at least reply_delay_ms later", "[sim][device]") {
    struct Row {
        double delay_ms, arrival_ms, reply_ms;
    };
    const Row rows[] = {
        {0.5, 100.0, 125.0},   // on a boundary: too late for it
        {0.5, 99.4, 100.0},    // 0.6 ms before one: answered on it
        {0.5, 99.6, 125.0},    // 0.4 ms before: the next one
        {0.5, 124.5, 125.0},   // exactly reply_delay_ms before
        {0.5, 110.0, 125.0},
        {0.0, 100.0, 100.0},   // no least delay: a request on a boundary is answered on it
        {0.0, 100.001, 125.0},
        {25.0, 100.0, 125.0},  // a whole period: always the boundary after the next
        {25.0, 100.001, 150.0},
    };
    for (const Row& row : rows) {
        CAPTURE(row.delay_ms, row.arrival_ms);
        Harness h(grid_config(row.delay_ms));
        h.now = static_cast<std::int64_t>(row.arrival_ms * kMs);
        h.device.receive("VV\n", h.now);
        CHECK(first_emit_ns(h, 60) == static_cast<std::int64_t>(row.reply_ms * kMs));
    }
}

TEST_CASE("scan-grid: a host answering each reply at once sees one reply per scan period", "[sim][device]") {
    // The real unit's VV, PP, II came 23-25 ms apart: each request, sent as soon as the previous
    // reply arrived, waits for the next boundary.
    Harness h(grid_config(0.5));
    h.now = 3 * kMs;
    std::int64_t sent = h.now;
    std::vector<std::int64_t> gaps;
    for (const char* req : {"VV\n", "PP\n", "II\n", "BM\n", "VV\n"}) {
        h.device.receive(req, sent);
        const std::int64_t at = first_emit_ns(h, 60);
        gaps.push_back(at - sent);
        sent = at + 300'000;  // the host's turn-around: 0.3 ms
        h.now = sent;
    }
    CHECK(gaps.front() == 22 * kMs);
    for (std::size_t i = 1; i < gaps.size(); ++i) CHECK(gaps[i] == 25 * kMs - 300'000);
}

TEST_CASE("scan-grid: TM1 and II read the timer when they answer, and replies keep their order", "[sim][device]") {
    Harness h(grid_config(0.5));
    h.now = 3 * kMs;
    h.device.receive("TM0\nTM1\nTM1\nTM2\nBM\nII\n", h.now);
    const auto chunks = h.chunks(200);
    REQUIRE(chunks.size() == 6);
    for (std::size_t i = 0; i < chunks.size(); ++i) {
        CAPTURE(i);
        CHECK(chunks[i].emit_ns == static_cast<std::int64_t>(25 * (i + 1)) * kMs);  // one per boundary
    }
    const auto tm1 = [](const std::string& bytes) { return *r2d::scip::decode(split_lines(bytes)[2].substr(0, 4)); };
    CHECK(tm1(chunks[1].bytes) == 50);  // the timer at the reply, not at the request (3 ms)
    CHECK(tm1(chunks[2].bytes) == 75);
    CHECK(chunks[5].bytes.find("TIME:000096;") != std::string::npos);  // 150 ms
    CHECK(chunks[5].bytes.find("LASR:ON") != std::string::npos);
}

TEST_CASE("scan-grid: MD's acknowledgement comes first, the stream starts at it, QT after the block in flight",
          "[sim][device]") {
    Harness h(grid_config(0.5));
    h.now = 103 * kMs;
    h.device.receive("MD0000108001000\n", h.now);
    auto chunks = h.chunks(100);  // ack at 125; scans from 125, 150, 175 sent by 203 ms
    REQUIRE(chunks.size() == 4);
    CHECK(chunks[0].bytes == "MD0000108001000\n00P\n\n");
    CHECK(chunks[0].emit_ns == 125 * kMs);
    for (std::size_t i = 1; i < chunks.size(); ++i) {
        REQUIRE(chunks[i].scan);
        CHECK(chunks[i].scan->step0_ns == static_cast<std::int64_t>(100 + 25 * i) * kMs);
        CHECK(chunks[i].emit_ns == chunks[i].scan->step0_ns + 18'750'000);
    }
    // At 210 ms the scan of 200 ms is under way (sent at 218.75): then QT, on the boundary of 225.
    h.now = 210 * kMs;
    h.device.receive("QT\n", h.now);
    chunks = h.chunks(100);
    REQUIRE(chunks.size() == 2);
    CHECK(chunks[0].kind == ChunkKind::scan);
    CHECK(chunks[1].bytes == "QT\n00P\n\n");
    CHECK(chunks[1].emit_ns == 225 * kMs);
}

TEST_CASE("immediate replies with no delay and no jitter go out at the request instant", "[sim][device]") {
    DeviceConfig c = exact_config();
    c.timing.reply_delay_ms = 0.0;
    Harness h(c);
    h.now = 7'654'321;
    h.device.receive("VV\nPP\n", h.now);
    const auto chunks = h.chunks(2);
    REQUIRE(chunks.size() == 2);
    CHECK(chunks[0].emit_ns == 7'654'321);
    CHECK(chunks[1].emit_ns == 7'654'321);
    CHECK(split_lines(chunks[1].bytes)[0] == "PP");
}

TEST_CASE("the boot delay ignores requests until the sensor is up", "[sim][device]") {
    DeviceConfig c = exact_config();
    c.timing.boot_delay_ms = 100;
    Harness h(c);
    CHECK(h.send("VV\n", 50) == "");
    CHECK(h.device.counters().requests_ignored == 1);
    h.run(60);
    CHECK(h.send("BM\n") == "BM\n00P\n\n");
}

TEST_CASE("§10.1 configurables", "[sim][device]") {
    SECTION("SCIP2.0 status") {
        DeviceConfig c = exact_config();
        c.protocol.scip20_status = r2d::scip::Status::of('0', 'E');
        Harness h(c);
        CHECK(h.send("SCIP2.0\n") == "SCIP2.0\n0Ee\n\n");
    }
    SECTION("TM mode status 10") {
        DeviceConfig c = exact_config();
        c.protocol.tm_mode_status = r2d::scip::Status::of('1', '0');
        Harness h(c);
        h.send("TM0\n");
        CHECK(h.send("QT\n") == "QT\n10Q\n\n");
        CHECK(h.send("BM\n") == "BM\n10Q\n\n");
    }
    SECTION("TM1 outside adjust mode answers") {
        DeviceConfig c = exact_config();
        c.protocol.tm1_answers_outside_adjust = true;
        c.timing.timer_start_ms = kCaptureTimerMs;
        Harness h(c);
        CHECK(h.send("TM1\n") == "TM1\n00P\nBI7@2\n\n");
    }
    SECTION("GS/MS and GE refused") {
        DeviceConfig c = exact_config();
        c.protocol.two_char_supported = false;
        c.protocol.ge_supported = false;
        Harness h(c);
        h.send("BM\n");
        CHECK(h.send("GS0000108001\n") == "GS0000108001\n0Ee\n\n");
        CHECK(h.send("MS0000108001000\n") == "MS0000108001000\n0Ee\n\n");
        CHECK(h.send("GE0000108001\n") == "GE0000108001\n0Ee\n\n");
        CHECK(h.send("ME0000108001001\n").substr(0, 20) == "ME0000108001001\n00P\n");
    }
    SECTION("HS status") {
        DeviceConfig c = exact_config();
        c.protocol.hs_status = r2d::scip::Status::of('0', '3');
        Harness h(c);
        CHECK(h.send("HS0\n") == "HS0\n03S\n\n");
    }
    SECTION("SS when the rate is already set") {
        DeviceConfig c = exact_config();
        c.protocol.ss_already_set_status = r2d::scip::Status::of('0', '3');
        Harness h(c);
        CHECK(h.send("SS115200\n") == "SS115200\n03S\n\n");
        CHECK(h.send("SS057600\n") == "SS057600\n00P\n\n");
        CHECK(h.send("SS057600\n") == "SS057600\n03S\n\n");
        CHECK(h.send("RS\n") == "RS\n00P\n\n");
        CHECK(h.send("SS115200\n") == "SS115200\n03S\n\n");  // RS restores the rate
    }
    SECTION("RT supported: resets like RS") {
        DeviceConfig c = exact_config();
        c.protocol.rt_supported = true;
        Harness h(c);
        h.run(300);
        h.send("BM\n");
        CHECK(h.send("RT\n") == "RT\n00P\n\n");
        CHECK_FALSE(h.device.laser_on());
        CHECK(h.device.timer_ms(h.now) <= 5);
    }
    SECTION("DB supported: failure and recovery in the stream") {
        DeviceConfig c = exact_config();
        c.protocol.db_supported = true;
        Harness h(c);
        CHECK(h.send("DB10\n") == "DB10\n03S\n\n");
        CHECK(h.send("DBxx\n") == "DBxx\n01Q\n\n");
        CHECK(h.send("DB07\n") == "DB07\n01Q\n\n");
        h.device.receive("MD0000000100000\n", h.now);
        h.run(40);
        CHECK(h.send("DB02\n") == "DB02\n00P\n\n");
        CHECK(h.send("DB05\n") == "DB05\n02R\n\n");
        const std::string failing = h.run(60);
        CHECK(failing.find("\n50U\n\n") != std::string::npos);
        h.send("DB10\n");
        const std::string back = h.run(60);
        CHECK(back.find("\n98a\n\n") != std::string::npos);
        CHECK(back.find("\n99b\n") != std::string::npos);
    }
    SECTION("repeated-command status") {
        DeviceConfig c = exact_config();
        c.protocol.repeated_command_status = r2d::scip::Status::of('0', 'A');
        Harness h(c);
        h.device.receive("MD0000000100000\n", 0);
        h.run(1);
        CHECK(h.send("MD0000000100000\n", 1) == "MD0000000100000\n0Aa\n\n");
    }
    SECTION("SCSP checksum truncated at <- gives K") {
        DeviceConfig c = exact_config();
        c.protocol.scsp_checksum_truncated = true;
        Harness h(c);
        CHECK(h.send("II\n").find("SCSP:Initial(2400[rpm])<-Default setting by user;K\n") != std::string::npos);
    }
    SECTION("II TIME as 4 SCIP characters") {
        DeviceConfig c = exact_config();
        c.protocol.ii_time_scip4 = true;
        c.timing.timer_start_ms = kCaptureTimerMs;
        Harness h(c);
        h.device.receive("II\n", 0);
        const std::string ii = h.run(2);
        const std::string line = "TIME:BI7@";
        CHECK(ii.find(line + ";" + checksum(line) + "\n") != std::string::npos);
    }
    SECTION("identity and geometry: the Sample unit") {
        DeviceConfig c = exact_config();
        c.identity.serial = "H0902680";
        c.identity.firmware = "1.16.01(16/Nov./2009)";
        c.identity.pp.afrt = 562;
        c.identity.pp.amax = 1100;
        Harness h(c);
        const std::string vv = h.send("VV\n");
        CHECK(vv.find("SERI:H0902680;") != std::string::npos);
        CHECK(vv.find("FIRM:1.16.01(16/Nov./2009);") != std::string::npos);
        const std::string pp = h.send("PP\n");
        CHECK(pp.find("AFRT:562;") != std::string::npos);
        CHECK(pp.find("AMAX:1100;") != std::string::npos);
        CHECK(h.send("MD0000110001001\n").substr(16, 3) == "00P");
        CHECK(h.send("MD0000110101001\n") == "MD0000110101001\n04T\n\n");
    }
}

TEST_CASE("the same seed gives the same bytes, another seed other noise", "[sim][device]") {
    const auto run = [](std::uint64_t seed) {
        DeviceConfig c;  // default jitter and noise
        c.seed = seed;
        Harness h(c);
        h.device.receive("BM\nME0000108001005\nVV\n", 3 * kMs);
        std::string out = h.run(200);
        h.device.receive("II\nTM0\nTM1\nTM2\n", h.now);
        out += h.run(20);
        return out;
    };
    const std::string a = run(7);
    CHECK(a == run(7));
    CHECK(a != run(8));
    CHECK(a.size() > 30000);
}

TEST_CASE("the poll rhythm does not change the output", "[sim][device]") {
    DeviceConfig c;
    Harness coarse(c), fine(c);
    coarse.device.receive("MD0000108001004\nVV\n", 0);
    fine.device.receive("MD0000108001004\nVV\n", 0);
    std::string a;
    for (auto& ch : coarse.device.poll(500 * kMs)) a += ch.bytes;
    std::string b = fine.run(500);
    CHECK(a == b);
}

TEST_CASE("next_event_ns tells the server when to poll", "[sim][device]") {
    Harness h;
    CHECK_FALSE(h.device.next_event_ns());
    h.device.receive("VV\n", 0);
    REQUIRE(h.device.next_event_ns());
    CHECK(*h.device.next_event_ns() == 500'000);
    CHECK(h.device.poll(499'999).empty());
    CHECK(h.device.poll(500'000).size() == 1);
    CHECK_FALSE(h.device.next_event_ns());
}

TEST_CASE("over-long request lines are discarded", "[sim][device]") {
    Harness h;
    CHECK(h.send(std::string(1000, 'A') + "\nBM\n") == "BM\n00P\n\n");
    CHECK(h.device.counters().input_lines_discarded == 1);
}

TEST_CASE("an invalid geometry is refused at construction", "[sim][device]") {
    DeviceConfig c = exact_config();
    c.identity.pp.afrt = 5000;
    CHECK_THROWS_AS(Utm30lxDevice(c, default_scene(), nullptr), std::invalid_argument);
}

TEST_CASE("random input never breaks the framing", "[sim][device]") {
    // Bytes biased towards command letters, digits, tags and terminators, so that many lines are
    // near-valid requests; every output chunk must still be one whole LF-terminated block.
    const std::string alphabet = "MDSEGTQBIVPRHCN0123456789;.@_ +x\n\n\r%$";
    std::mt19937_64 rng(1234);
    DeviceConfig c;
    c.protocol.db_supported = true;
    c.protocol.rt_supported = true;
    Harness h(c);
    std::size_t chunks_seen = 0;
    for (int round = 0; round < 400; ++round) {
        std::string input;
        const auto n = 1 + rng() % 60;
        for (std::size_t i = 0; i < n; ++i) {
            input += (rng() % 50 == 0) ? static_cast<char>(rng() & 0xFF) : alphabet[rng() % alphabet.size()];
        }
        h.device.receive(input, h.now);
        for (const auto& chunk : h.chunks(3)) {
            ++chunks_seen;
            REQUIRE(chunk.bytes.size() >= 2);
            CHECK(chunk.bytes.substr(chunk.bytes.size() - 2) == "\n\n");
            // The status line follows the echo and carries its checksum.
            const auto lines = split_lines(chunk.bytes);
            REQUIRE(lines.size() >= 2);
            REQUIRE(lines[1].size() == 3);
            CHECK(lines[1][2] == checksum(lines[1].substr(0, 2)));
        }
    }
    CHECK(chunks_seen > 200);
}
