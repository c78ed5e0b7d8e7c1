// The incremental reply decoder: worked frames, the real unit's texts, scan layouts, tolerance
// variants, every error path with its resynchronisation, and chunking invariance.
#include "scip_test_util.hpp"

#include <catch2/catch.hpp>

#include "support/live_heap.hpp"

#include <map>

using namespace r2d::scip;
using namespace r2d::scip::test;
using namespace r2d::test;

namespace {

const std::string kVV =
    "VV\n00P\n"
    "VEND:Hokuyo Automatic Co.,Ltd.;[\n"
    "PROD:SOKUIKI Sensor TOP-URG UTM-30LX;P\n"
    "FIRM:P.1.05(17/Apr./2009);M\n"
    "PROT:SCIP 2.0;N\n"
    "SERI:00903971;:\n"
    "\n";
const std::string kPP =
    "PP\n00P\n"
    "MODL:UTM-30LX(Hokuyo Automatic Co.,Ltd.);U\n"
    "DMIN:23;7\n"
    "DMAX:60000;J\n"
    "ARES:1440;^\n"
    "AMIN:0;?\n"
    "AMAX:1080;Z\n"
    "AFRT:540;0\n"
    "SCAN:2400;U\n"
    "\n";
const std::string kII =
    "II\n00P\n"
    "MODL:UTM-30LX(Hokuyo Automatic Co.,Ltd.);U\n"
    "LASR:ON;9\n"
    "SCSP:Initial(2400[rpm])<-Default setting by user;1\n"
    "MESM:CLASSIC;^\n"
    "SBPS:USB Full Speed;P\n"
    "TIME:4991D0;d\n"
    "STAT:Sensor works well.;8\n"
    "\n";

const std::string kGD = "GD0540054001\n00P\nBI7@2\n0CBe\n\n";
const std::string kMDAck = "MD0540054201001\n00P\n\n";
const std::string kMDBlock = "MD0540054201000\n99b\nBI7@2\n0CB0CH0011\n\n";
const std::string kMEAck = "ME0540054101001\n00P\n\n";
const std::string kMEBlock = "ME0540054101000\n99b\nBI7@2\n0CB1>80CH1=nc\n\n";
const std::string kTM1 = "TM1\n00P\nBI7@2\n\n";

void check_info(const Reply& r, const std::vector<std::pair<std::string, std::string>>& expected) {
    REQUIRE(r.info.size() == expected.size());
    for (std::size_t i = 0; i < expected.size(); ++i) {
        CAPTURE(i);
        CHECK(r.info[i].key == expected[i].first);
        CHECK(r.info[i].value == expected[i].second);
        CHECK_FALSE(r.info[i].checksum_variant);
    }
}

std::string me_full_block(std::uint32_t seed, unsigned remaining = 0) {
    const auto ranges = test_ranges(1081, seed);
    const auto intens = test_intensities(1081, seed);
    return scan_block(data_block_echo("ME0000108001000", remaining), Status::of('9', '9'), 1000 + seed * 25,
                      ranges, intens, 3);
}

std::string md_full_block(std::uint32_t seed) {
    return scan_block("MD0000108001000", Status::of('9', '9'), 2000 + seed * 25, test_ranges(1081, seed), {}, 3);
}

}  // namespace

// ------------------------------------------------------------------------------------------------

TEST_CASE("the worked frames of §3.2", "[scip][decoder]") {
    SECTION("GD single step") {
        const auto ev = decode_invariant(kGD);
        const Decoded d = decode_all(kGD);
        REQUIRE(d.replies.size() == 1);
        REQUIRE(ev.size() == 1);
        const Reply& r = d.replies[0];
        CHECK(r.kind == ReplyKind::scan);
        CHECK(r.command == Command::gd);
        CHECK(r.echo == "GD0540054001");
        CHECK(r.status == Status::of('0', '0'));
        CHECK(r.timestamp_ms == 4821456);
        CHECK(r.scan.start_step == 540);
        CHECK(r.scan.end_step == 540);
        CHECK(r.scan.cluster == 1);
        CHECK(r.ranges_mm == std::vector<std::uint32_t>{1234});
        CHECK(r.intensities.empty());
    }
    SECTION("MD acknowledgement then its data block with remaining 00") {
        const Decoded d = decode_all(kMDAck + kMDBlock);
        REQUIRE(d.errors.empty());
        REQUIRE(d.replies.size() == 2);
        CHECK(d.replies[0].kind == ReplyKind::status);
        CHECK(d.replies[0].command == Command::md);
        CHECK(d.replies[0].echo == "MD0540054201001");
        CHECK(d.replies[0].status.accepted());
        CHECK(d.replies[0].ranges_mm.empty());
        const Reply& r = d.replies[1];
        CHECK(r.kind == ReplyKind::scan);
        CHECK(r.command == Command::md);
        CHECK(r.echo == "MD0540054201000");
        CHECK(r.status == Status::of('9', '9'));
        CHECK(r.scan.count == 0);  // remaining
        CHECK(r.scan.start_step == 540);
        CHECK(r.scan.end_step == 542);
        CHECK(r.timestamp_ms == 4821456);
        CHECK(r.ranges_mm == std::vector<std::uint32_t>{1234, 1240, 1});
        CHECK(decode_invariant(kMDAck + kMDBlock) == d.events);
    }
    SECTION("ME with intensities") {
        const Decoded d = decode_all(kMEAck + kMEBlock);
        REQUIRE(d.errors.empty());
        REQUIRE(d.replies.size() == 2);
        CHECK(d.replies[0].kind == ReplyKind::status);
        const Reply& r = d.replies[1];
        CHECK(r.kind == ReplyKind::scan);
        CHECK(r.command == Command::me);
        CHECK(r.ranges_mm == std::vector<std::uint32_t>{1234, 1240});
        CHECK(r.intensities == std::vector<std::uint32_t>{5000, 4990});
        CHECK(r.timestamp_ms == 4821456);
    }
    SECTION("TM1") {
        REQUIRE(kTM1.size() == 15);
        const Decoded d = decode_all(kTM1);
        REQUIRE(d.replies.size() == 1);
        CHECK(d.errors.empty());
        CHECK(d.replies[0].kind == ReplyKind::time);
        CHECK(d.replies[0].command == Command::tm1);
        CHECK(d.replies[0].timestamp_ms == 4821456);
    }
    SECTION("TM0 and TM2 are status replies") {
        const Decoded d = decode_all("TM0\n00P\n\nTM2\n00P\n\nTM1\n04T\n\n");
        REQUIRE(d.replies.size() == 3);
        CHECK(d.replies[0].kind == ReplyKind::status);
        CHECK(d.replies[1].command == Command::tm2);
        CHECK(d.replies[2].kind == ReplyKind::status);  // TM1 refused: no timestamp line
        CHECK(d.replies[2].status == Status::of('0', '4'));
    }
}

TEST_CASE("the real unit's VV, PP and II replies byte-exact", "[scip][decoder]") {
    const Decoded d = decode_all(kVV + kPP + kII);
    REQUIRE(d.errors.empty());
    REQUIRE(d.replies.size() == 3);
    CHECK(decode_invariant(kVV + kPP + kII) == d.events);

    const Reply& vv = d.replies[0];
    CHECK(vv.kind == ReplyKind::info);
    CHECK(vv.command == Command::vv);
    check_info(vv, {{"VEND", "Hokuyo Automatic Co.,Ltd."},
                    {"PROD", "SOKUIKI Sensor TOP-URG UTM-30LX"},
                    {"FIRM", "P.1.05(17/Apr./2009)"},
                    {"PROT", "SCIP 2.0"},
                    {"SERI", "00903971"}});  // its checksum is ':'
    CHECK(vv.info_value("SERI") == "00903971");
    CHECK(vv.info_value("NOPE").empty());

    const Reply& pp = d.replies[1];
    CHECK(pp.kind == ReplyKind::info);
    CHECK(pp.command == Command::pp);
    check_info(pp, {{"MODL", "UTM-30LX(Hokuyo Automatic Co.,Ltd.)"},
                    {"DMIN", "23"},
                    {"DMAX", "60000"},
                    {"ARES", "1440"},
                    {"AMIN", "0"},
                    {"AMAX", "1080"},
                    {"AFRT", "540"},
                    {"SCAN", "2400"}});

    const Reply& ii = d.replies[2];
    CHECK(ii.kind == ReplyKind::info);
    CHECK(ii.command == Command::ii);
    check_info(ii, {{"MODL", "UTM-30LX(Hokuyo Automatic Co.,Ltd.)"},
                    {"LASR", "ON"},
                    {"SCSP", "Initial(2400[rpm])<-Default setting by user"},
                    {"MESM", "CLASSIC"},
                    {"SBPS", "USB Full Speed"},
                    {"TIME", "4991D0"},
                    {"STAT", "Sensor works well."}});
}

TEST_CASE("info lines are parsed by position", "[scip][decoder]") {
    // A value containing ':' and ';', and a checksum that is itself ';'.
    std::string vv = "VV\n00P\n";
    std::string value;
    for (char c = 'a'; c <= 'z' && value.empty(); ++c)
        for (char e = 'a'; e <= 'z'; ++e) {
            const std::string v = std::string("x:;") + c + e;
            if (checksum("KEYS:" + v) == ';') {
                value = v;
                break;
            }
        }
    REQUIRE_FALSE(value.empty());
    vv += "KEYS:" + value + ";;\n";
    append_info_line(vv, "K", "");
    vv += "\n";
    const Decoded d = decode_all(vv);
    REQUIRE(d.errors.empty());
    REQUIRE(d.replies.size() == 1);
    REQUIRE(d.replies[0].info.size() == 2);
    CHECK(d.replies[0].info[0].key == "KEYS");
    CHECK(d.replies[0].info[0].value == value);
    CHECK(d.replies[0].info[1].key == "K");
    CHECK(d.replies[0].info[1].value.empty());
}

TEST_CASE("tolerated info checksum variants", "[scip][decoder]") {
    SECTION("II SCSP summed only up to '<-' (hokuyoaist's workaround)") {
        std::string ii = kII;
        const std::string full = "SCSP:Initial(2400[rpm])<-Default setting by user;1\n";
        const std::string cut = "SCSP:Initial(2400[rpm])<-Default setting by user;K\n";
        ii.replace(ii.find(full), full.size(), cut);
        const Decoded d = decode_all(ii);
        REQUIRE(d.errors.empty());
        REQUIRE(d.replies.size() == 1);
        const auto& info = d.replies[0].info;
        REQUIRE(info.size() == 7);
        CHECK(info[2].key == "SCSP");
        CHECK(info[2].value == "Initial(2400[rpm])<-Default setting by user");
        CHECK(info[2].checksum_variant);
        for (std::size_t i = 0; i < info.size(); ++i)
            if (i != 2) CHECK_FALSE(info[i].checksum_variant);
    }
    SECTION("the '<-' rule applies to II's SCSP only") {
        const std::string pp = "PP\n00P\nSCSP:Initial(2400[rpm])<-Default setting by user;K\n\n";
        const Decoded d = decode_all(pp);
        REQUIRE(d.replies.empty());
        REQUIRE(d.errors.size() == 1);
        CHECK(d.errors[0].kind == DecodeErrorKind::bad_checksum);
        CHECK(d.errors[0].command == Command::pp);
        CHECK(d.errors[0].discarded_bytes == pp.size());
    }
    SECTION("sum including the ';' (urg_library's second form)") {
        const std::string pp = "PP\n00P\nDMIN:23;2\nDMAX:60000;J\n\n";
        const Decoded d = decode_all(pp);
        REQUIRE(d.errors.empty());
        REQUIRE(d.replies.size() == 1);
        REQUIRE(d.replies[0].info.size() == 2);
        CHECK(d.replies[0].info[0].value == "23");
        CHECK(d.replies[0].info[0].checksum_variant);
        CHECK_FALSE(d.replies[0].info[1].checksum_variant);
    }
    SECTION("any other checksum is an error, and the next block decodes") {
        const std::string bad = "PP\n00P\nDMIN:23;8\nDMAX:60000;J\n\n";
        const Decoded d = decode_all(bad + kTM1);
        REQUIRE(d.errors.size() == 1);
        CHECK(d.errors[0].kind == DecodeErrorKind::bad_checksum);
        CHECK(d.errors[0].echo == "PP");
        CHECK(d.errors[0].discarded_bytes == bad.size());
        REQUIRE(d.replies.size() == 1);
        CHECK(d.replies[0].kind == ReplyKind::time);
    }
}

TEST_CASE("info replies with an error status are status replies", "[scip][decoder]") {
    const Decoded d = decode_all("II\n0Ii\n\nVV;t\n00P\nPROT:SCIP 2.0;N\n\n");
    REQUIRE(d.errors.empty());
    REQUIRE(d.replies.size() == 2);
    CHECK(d.replies[0].kind == ReplyKind::status);
    CHECK(d.replies[0].status.text() == "0I");
    CHECK(d.replies[1].kind == ReplyKind::info);
    CHECK(d.replies[1].tag == "t");
    CHECK(d.replies[1].echo == "VV;t");
}

TEST_CASE("a full 1081-step ME block: 101 full lines and 22 characters", "[scip][decoder]") {
    const std::string block = me_full_block(7);
    const auto lines = lines_of(block);
    // echo, status, timestamp, 102 data lines, empty line
    REQUIRE(lines.size() == 3 + 102 + 1);
    for (std::size_t i = 3; i < 3 + 101; ++i) REQUIRE(lines[i].size() == 65);
    CHECK(lines[3 + 101].size() == 23);
    CHECK(lines.back().empty());

    const Decoded d = decode_all(block);
    REQUIRE(d.errors.empty());
    REQUIRE(d.replies.size() == 1);
    const Reply& r = d.replies[0];
    CHECK(r.kind == ReplyKind::scan);
    CHECK(r.command == Command::me);
    CHECK(r.timestamp_ms == 1000 + 7 * 25);
    CHECK(r.ranges_mm == test_ranges(1081, 7));
    CHECK(r.intensities == test_intensities(1081, 7));
    CHECK(r.ranges_mm[1081 / 3] == 1);
    CHECK(decode_invariant(block) == d.events);
}

TEST_CASE("a full 1081-step MD block: 50 full lines and 43 characters", "[scip][decoder]") {
    const std::string block = md_full_block(3);
    const auto lines = lines_of(block);
    REQUIRE(lines.size() == 3 + 51 + 1);
    for (std::size_t i = 3; i < 3 + 50; ++i) REQUIRE(lines[i].size() == 65);
    CHECK(lines[3 + 50].size() == 44);
    const Decoded d = decode_all(block);
    REQUIRE(d.errors.empty());
    REQUIRE(d.replies.size() == 1);
    CHECK(d.replies[0].ranges_mm == test_ranges(1081, 3));
    CHECK(d.replies[0].intensities.empty());
}

TEST_CASE("data of an exact multiple of 64 characters ends with the empty line", "[scip][decoder]") {
    // 128 MD values = 384 characters = 6 full lines, no empty data line.
    const auto ranges = test_ranges(128, 11);
    const std::string block = scan_block("MD0000012701000", Status::of('9', '9'), 77, ranges, {}, 3);
    const auto lines = lines_of(block);
    REQUIRE(lines.size() == 3 + 6 + 1);
    CHECK(lines[8].size() == 65);
    CHECK(lines[9].empty());
    const Decoded d = decode_all(block);
    REQUIRE(d.errors.empty());
    REQUIRE(d.replies.size() == 1);
    CHECK(d.replies[0].ranges_mm == ranges);

    // The same count plus an extra empty data line would be one line too many: it is the
    // block end, and the following empty line is a stray one between blocks.
    const Decoded d2 = decode_all(block + "\n" + kTM1);
    CHECK(d2.errors.empty());
    CHECK(d2.replies.size() == 2);
}

TEST_CASE("values straddling 64-character line breaks", "[scip][decoder]") {
    SECTION("3-character values: the 22nd value spans lines 1 and 2") {
        std::vector<std::uint32_t> ranges(30);
        for (std::size_t i = 0; i < ranges.size(); ++i) ranges[i] = 1000 + 37 * static_cast<std::uint32_t>(i);
        ranges[21] = 0x3FFFF - 5;  // distinctive groups in every character
        std::string echo = "GD0000002901";
        const std::string block = scan_block(echo, Status::of('0', '0'), 5, ranges, {}, 3);
        const auto lines = lines_of(block);
        REQUIRE(lines[3].size() == 65);
        const std::string v21 = encode(ranges[21], 3);
        CHECK(lines[3][63] == v21[0]);
        CHECK(lines[4].substr(0, 2) == v21.substr(1));
        const Decoded d = decode_all(block);
        REQUIRE(d.errors.empty());
        REQUIRE(d.replies.size() == 1);
        CHECK(d.replies[0].ranges_mm == ranges);
    }
    SECTION("ME: an intensity straddles the break") {
        // Step 10 occupies characters 61..66: its intensity straddles.
        const auto ranges = test_ranges(20, 5);
        const auto intens = test_intensities(20, 5);
        const std::string block = scan_block("ME0100011901000", Status::of('9', '9'), 9, ranges, intens, 3);
        const Decoded d = decode_all(block);
        REQUIRE(d.errors.empty());
        REQUIRE(d.replies.size() == 1);
        CHECK(d.replies[0].ranges_mm == ranges);
        CHECK(d.replies[0].intensities == intens);
        CHECK(d.replies[0].scan.start_step == 100);
        CHECK(d.replies[0].scan.end_step == 119);
    }
    SECTION("MS/GS 2-character values") {
        const std::vector<std::uint32_t> ranges = {1234, 4095, 0, 1, 23, 60};
        const Decoded d = decode_all(scan_block("MS0000000501000", Status::of('9', '9'), 1, ranges, {}, 2) +
                                     scan_block("GS0000000501", Status::of('0', '0'), 2, ranges, {}, 2));
        REQUIRE(d.errors.empty());
        REQUIRE(d.replies.size() == 2);
        CHECK(d.replies[0].ranges_mm == ranges);
        CHECK(d.replies[1].ranges_mm == ranges);
        CHECK(d.replies[1].command == Command::gs);
    }
}

TEST_CASE("cluster count: ceil((end-start+1)/cluster) values, 00 as 01", "[scip][decoder]") {
    struct Row {
        const char* echo;
        std::size_t values;
    };
    const Row rows[] = {
        {"MD0000001003000", 4},  // 11 steps / 3
        {"MD0000001011000", 1},
        {"MD0000001000000", 11},  // cluster 00 behaves like 01
        {"MD0000108099000", 11},  // 1081 / 99
        {"GE0000001002", 6},
    };
    for (const Row& row : rows) {
        CAPTURE(row.echo);
        const Command c = parse_request(row.echo).command;
        const auto ranges = test_ranges(row.values, 2);
        const auto intens = has_intensity(c) ? test_intensities(row.values, 2) : std::vector<std::uint32_t>{};
        const Status st = is_continuous(c) ? Status::of('9', '9') : Status::of('0', '0');
        const Decoded d = decode_all(scan_block(row.echo, st, 3, ranges, intens, 3));
        REQUIRE(d.errors.empty());
        REQUIRE(d.replies.size() == 1);
        CHECK(d.replies[0].ranges_mm == ranges);
        CHECK(d.replies[0].intensities == intens);
    }
    SECTION("the floor rule: a unit that drops the partial last cluster") {
        // 11 steps by 3: 4 values by ceil, 3 by floor; both are accepted, as sent.
        for (const std::size_t values : {3u, 4u}) {
            const auto ranges = test_ranges(values, 5);
            const Decoded d = decode_all(scan_block("MD0000001003000", Status::of('9', '9'), 3, ranges, {}, 3) +
                                         scan_block("GE0000108003", Status::of('0', '0'), 4, test_ranges(360, 6),
                                                    test_intensities(360, 6), 3));
            REQUIRE(d.errors.empty());
            REQUIRE(d.replies.size() == 2);
            CHECK(d.replies[0].ranges_mm == ranges);
            CHECK(d.replies[1].ranges_mm.size() == 360);  // 1081 steps by 3, floor
        }
    }
    SECTION("one value too few or too many is an error") {
        const auto few = scan_block("MD0000001003000", Status::of('9', '9'), 3, test_ranges(2, 2), {}, 3);
        const auto many = scan_block("MD0000001003000", Status::of('9', '9'), 3, test_ranges(5, 2), {}, 3);
        const Decoded d = decode_all(few + many + kTM1);
        REQUIRE(d.errors.size() == 2);
        CHECK(d.errors[0].kind == DecodeErrorKind::truncated_block);
        CHECK(d.errors[0].discarded_bytes == few.size());
        CHECK(d.errors[1].kind == DecodeErrorKind::malformed_line);
        CHECK(d.errors[1].discarded_bytes == many.size());
        REQUIRE(d.replies.size() == 1);
        CHECK(d.replies[0].kind == ReplyKind::time);
    }
}

TEST_CASE("statuses other than the data statuses give status replies", "[scip][decoder]") {
    const std::string in = "MD0000108001000\n50U\n\n"  // hardware fault mid-stream
                           "MD0000108001000\n98a\n\n"  // resumed
                           "MD0000108001000\n0Bb\n\n"
                           "GD0000108001\n10Q\n\n"     // laser off
                           "ME0000108001000\n00P\n\n"  // acknowledgement
                           "BM\n02R\n\n"
                           "QT\n00P\n\n"
                           "RS\n00P\n\n"
                           "SCIP2.0\n00P\n\n"
                           "SS115200\n00P\n\n"
                           "CR00\n04T\n\n"
                           "HS0\n00P\n\n"
                           "RB\n0Ee\n\n"               // unknown command
                           "%SL;x\n0Ee\n\n"
                           "MD00\n0Cc\n\n"             // known command, too short
                           "QT;0123456789abcdefgh\n0Gg\n\n"  // tag too long, echoed anyway
                           "MD0000108001000;0123456789012345678901234567890123456789012345678901234567\n0Gg\n\n";
    const auto events = decode_invariant(in);
    const Decoded d = decode_all(in);
    REQUIRE(d.errors.empty());
    REQUIRE(d.replies.size() == 17);
    const std::pair<Command, const char*> expect[] = {
        {Command::md, "50"},      {Command::md, "98"}, {Command::md, "0B"}, {Command::gd, "10"},
        {Command::me, "00"},      {Command::bm, "02"}, {Command::qt, "00"}, {Command::rs, "00"},
        {Command::scip20, "00"},  {Command::ss, "00"}, {Command::cr, "04"}, {Command::hs, "00"},
        {Command::unknown, "0E"}, {Command::unknown, "0E"}, {Command::md, "0C"}, {Command::qt, "0G"},
        {Command::md, "0G"},
    };
    for (std::size_t i = 0; i < d.replies.size(); ++i) {
        CAPTURE(i);
        CHECK(d.replies[i].kind == ReplyKind::status);
        CHECK(d.replies[i].command == expect[i].first);
        CHECK(d.replies[i].status.text() == expect[i].second);
    }
    CHECK(d.replies[12].echo == "RB");
    CHECK(d.replies[13].tag == "x");
    CHECK(d.replies[15].tag == "0123456789abcdefgh");
}

TEST_CASE("tagged echoes and remaining counts", "[scip][decoder]") {
    const auto ranges = test_ranges(11, 4);
    std::string in = status_block("MD0000001001003;job.7", Status::of('0', '0'));
    for (unsigned remaining : {2u, 1u, 0u})
        in += scan_block(data_block_echo("MD0000001001003;job.7", remaining), Status::of('9', '9'), 100 + remaining,
                         ranges, {}, 3);
    const Decoded d = decode_all(in);
    REQUIRE(d.errors.empty());
    REQUIRE(d.replies.size() == 4);
    CHECK(d.replies[0].tag == "job.7");
    for (unsigned i = 1; i <= 3; ++i) {
        CAPTURE(i);
        CHECK(d.replies[i].kind == ReplyKind::scan);
        CHECK(d.replies[i].tag == "job.7");
        CHECK(d.replies[i].scan.tag == "job.7");
        CHECK(d.replies[i].scan.count == 3 - i);
        CHECK(d.replies[i].ranges_mm == ranges);
    }
}

TEST_CASE("run-on input: many blocks in one buffer", "[scip][decoder]") {
    std::string in = kVV + kPP + kII + "BM\n00P\n\n" + status_block("ME0000108001000", Status::of('0', '0'));
    for (std::uint32_t i = 0; i < 20; ++i) in += me_full_block(i);
    in += "QT\n00P\n\n" + kTM1 + kGD;
    const auto events = decode_invariant(in);
    const Decoded d = decode_all(in);
    REQUIRE(d.errors.empty());
    REQUIRE(d.replies.size() == 3 + 2 + 20 + 3);
    for (std::uint32_t i = 0; i < 20; ++i) {
        const Reply& r = d.replies[5 + i];
        CHECK(r.kind == ReplyKind::scan);
        CHECK(r.timestamp_ms == 1000 + i * 25);
        CHECK(r.ranges_mm == test_ranges(1081, i));
    }
    CHECK(d.replies.back().command == Command::gd);
}

// ------------------------------------------------------------------------------------------------
// Errors and resynchronisation

TEST_CASE("garbage before a block, with an LF before the echo", "[scip][decoder]") {
    const std::string garbage = "\x13\xff junk\nmore junk\n";
    const std::string in = garbage + kMDBlock + kTM1;
    const auto events = decode_invariant(in);
    const Decoded d = decode_all(in);
    REQUIRE(d.errors.size() == 1);
    CHECK(d.errors[0].kind == DecodeErrorKind::unexpected_echo);
    CHECK(d.errors[0].command == Command::unknown);
    CHECK(d.errors[0].discarded_bytes == garbage.size());
    REQUIRE(d.replies.size() == 2);
    CHECK(d.replies[0].ranges_mm == std::vector<std::uint32_t>{1234, 1240, 1});
    CHECK(d.replies[1].kind == ReplyKind::time);
    REQUIRE(events.size() == 3);
    CHECK(events[0].rfind("error unexpected echo", 0) == 0);
}

TEST_CASE("garbage glued to an echo without LF", "[scip][decoder]") {
    SECTION("before a data block") {
        const std::string garbage = "\x13\xffjunk";
        const std::string in = garbage + "MD0000108001000\n99b\n" + md_full_block(1).substr(20) + kTM1;
        const auto events = decode_invariant(in);
        const Decoded d = decode_all(in);
        REQUIRE(d.errors.size() == 1);
        CHECK(d.errors[0].kind == DecodeErrorKind::unexpected_echo);
        CHECK(d.errors[0].discarded_bytes == garbage.size());
        REQUIRE(d.replies.size() == 2);
        CHECK(d.replies[0].echo == "MD0000108001000");
        CHECK(d.replies[0].ranges_mm == test_ranges(1081, 1));
    }
    SECTION("every untagged echo length") {
        for (const char* echo : {"MD0000108001000", "GD0000108001", "SS115200", "SCIP2.0", "CR00", "TM0", "QT"}) {
            CAPTURE(echo);
            const std::string in = std::string("\x01\x02zz") + echo + "\n00P\n\n";
            const Decoded d = decode_all(in);
            if (parse_request(echo).command == Command::gd) {
                // GD with 00 needs data: not part of this check.
                continue;
            }
            REQUIRE(d.errors.size() == 1);
            CHECK(d.errors[0].kind == DecodeErrorKind::unexpected_echo);
            CHECK(d.errors[0].discarded_bytes == 4);
            REQUIRE(d.replies.size() == 1);
            CHECK(d.replies[0].echo == echo);
            CHECK(d.replies[0].kind == ReplyKind::status);
        }
    }
    SECTION("after more than kMaxLineBytes of garbage") {
        const std::string garbage(300, '\x07');
        const std::string in = garbage + kMDBlock;
        const auto events = decode_invariant(in);
        const Decoded d = decode_all(in);
        REQUIRE(d.errors.size() == 1);
        CHECK(d.errors[0].kind == DecodeErrorKind::oversize_line);
        CHECK(d.errors[0].discarded_bytes == 300);
        REQUIRE(d.replies.size() == 1);
        CHECK(d.replies[0].ranges_mm == std::vector<std::uint32_t>{1234, 1240, 1});
    }
}

TEST_CASE("a garbage line followed by a good block does not swallow it", "[scip][decoder]") {
    // Each line after garbage is retried as an echo: the status line of the good block must not
    // be taken as the garbage's status.
    const std::string in = std::string("garbage-line-1\n") + "\x01\x02\n" + kMEBlock + "xx\n" + kGD;
    const auto events = decode_invariant(in);
    const Decoded d = decode_all(in);
    REQUIRE(d.errors.size() == 2);
    CHECK(d.errors[0].kind == DecodeErrorKind::unexpected_echo);
    CHECK(d.errors[0].discarded_bytes == 15 + 3);
    CHECK(d.errors[1].kind == DecodeErrorKind::unexpected_echo);
    CHECK(d.errors[1].discarded_bytes == 3);
    REQUIRE(d.replies.size() == 2);
    CHECK(d.replies[0].command == Command::me);
    CHECK(d.replies[1].command == Command::gd);
}

TEST_CASE("an unreadable echo followed by a status line drops that whole block", "[scip][decoder]") {
    const std::string damaged = std::string("\x01\x02\x03\n99b\nBI7@2\n0CB0CH0011\n\n");
    const Decoded d = decode_all(damaged + kGD);
    REQUIRE(d.errors.size() == 1);
    CHECK(d.errors[0].kind == DecodeErrorKind::unexpected_echo);
    CHECK(d.errors[0].discarded_bytes == damaged.size());
    REQUIRE(d.replies.size() == 1);
    CHECK(d.replies[0].command == Command::gd);
    CHECK(decode_invariant(damaged + kGD) == d.events);
}

TEST_CASE("bad checksums: status, timestamp, data", "[scip][decoder]") {
    struct Row {
        const char* name;
        std::string block;
    };
    std::string bad_status = kMDBlock;
    bad_status.replace(bad_status.find("99b"), 3, "99c");
    std::string bad_stamp = kMDBlock;
    bad_stamp.replace(bad_stamp.find("BI7@2"), 5, "BI7@3");
    std::string bad_data = kMDBlock;
    bad_data.replace(bad_data.find("0CB0CH0011"), 10, "0CB0CH0012");
    std::string bad_tm1 = kTM1;
    bad_tm1.replace(bad_tm1.find("BI7@2"), 5, "BI7A2");
    std::string bad_ack = kMDAck;
    bad_ack.replace(bad_ack.find("00P"), 3, "00Q");
    // A corrupted line in the middle of a full ME block.
    std::string bad_full = me_full_block(9);
    {
        const std::size_t line50 = bad_full.find('\n', 0);
        std::size_t pos = line50;
        for (int i = 0; i < 50; ++i) pos = bad_full.find('\n', pos + 1);
        bad_full[pos + 10] = static_cast<char>(bad_full[pos + 10] == '0' ? '1' : '0');
    }
    const Row rows[] = {
        {"status", bad_status}, {"timestamp", bad_stamp}, {"data", bad_data},
        {"tm1", bad_tm1},       {"ack status", bad_ack},  {"full ME data line", bad_full},
    };
    for (const Row& row : rows) {
        CAPTURE(row.name);
        const std::string in = row.block + kMEBlock;
        const auto events = decode_invariant(in);
        const Decoded d = decode_all(in);
        REQUIRE(d.errors.size() == 1);
        CHECK(d.errors[0].kind == DecodeErrorKind::bad_checksum);
        CHECK(d.errors[0].echo == lines_of(row.block)[0]);
        CHECK(d.errors[0].command == parse_request(lines_of(row.block)[0]).command);
        CHECK(d.errors[0].discarded_bytes == row.block.size());
        REQUIRE(d.replies.size() == 1);
        CHECK(d.replies[0].intensities == std::vector<std::uint32_t>{5000, 4990});
    }
}

TEST_CASE("malformed lines", "[scip][decoder]") {
    struct Row {
        const char* name;
        std::string block;
    };
    auto with_checksum = [](std::string payload) { return payload + checksum(payload); };
    const Row rows[] = {
        {"timestamp too short", "MD0540054201000\n99b\n" + with_checksum("BI7") + "\n0CB0CH0011\n\n"},
        {"data character outside the encoding", "MD0540054201000\n99b\nBI7@2\n" + with_checksum("0CB0CH00p") + "\n\n"},
        {"timestamp character outside the encoding", "TM1\n00P\n" + with_checksum("BI7p") + "\n\n"},
        {"short data line in the middle",
         "MD0000002201000\n99b\nBI7@2\n" + with_checksum(std::string(30, '0')) + "\n" +
             with_checksum(std::string(39, '0')) + "\n\n"},
        {"data line longer than 64", "MD0000002201000\n99b\nBI7@2\n" + with_checksum(std::string(65, '0')) + "\n\n"},
        {"more data than announced", "MD0540054201000\n99b\nBI7@2\n" + with_checksum("0CB0CH0010CB") + "\n\n"},
        {"extra line after a status reply", "BM\n00P\nextra\n\n"},
        {"extra line after TM1", "TM1\n00P\nBI7@2\nBI7@2\n\n"},
        {"info line without ';'", "VV\n00P\nVEND:Hokuyo\n\n"},
        {"info line without ':'", "VV\n00P\nVENDHokuyo;x\n\n"},
        {"status line too long", "BM\n00PP\n\n"},
        {"CR before LF on the status line", "BM\n00P\r\n\n"},
        {"CR before LF on a data line", "MD0540054201000\n99b\nBI7@2\n0CB0CH0011\r\n\n"},
        {"scan echo with end before start and status 99", "MD0542054001000\n99b\nBI7@2\n0CB0CH0011\n\n"},
        {"echo then empty line", "BM\n\n"},
    };
    for (const Row& row : rows) {
        CAPTURE(row.name);
        const std::string in = row.block + kGD;
        const auto events = decode_invariant(in);
        const Decoded d = decode_all(in);
        REQUIRE(d.errors.size() == 1);
        CHECK(d.errors[0].kind == DecodeErrorKind::malformed_line);
        CHECK(d.errors[0].echo == lines_of(row.block)[0]);
        CHECK(d.errors[0].discarded_bytes == row.block.size());
        CHECK_FALSE(d.errors[0].detail.empty());
        REQUIRE(d.replies.size() == 1);
        CHECK(d.replies[0].command == Command::gd);
    }
}

TEST_CASE("oversize lines", "[scip][decoder]") {
    SECTION("inside a data block") {
        const std::string block = "MD0000108001000\n99b\nBI7@2\n" + std::string(500, '0') + "\n\n";
        const Decoded d = decode_all(block + kGD);
        REQUIRE(d.errors.size() == 1);
        CHECK(d.errors[0].kind == DecodeErrorKind::oversize_line);
        CHECK(d.errors[0].command == Command::md);
        CHECK(d.errors[0].discarded_bytes == block.size());
        REQUIRE(d.replies.size() == 1);
        CHECK(decode_invariant(block + kGD) == d.events);
    }
    SECTION("between blocks, with an LF") {
        const std::string line = std::string(Decoder::kMaxLineBytes + 1, 'A') + "\n";
        const Decoded d = decode_all(line + kGD);
        REQUIRE(d.errors.size() == 1);
        CHECK(d.errors[0].kind == DecodeErrorKind::oversize_line);
        CHECK(d.errors[0].discarded_bytes == line.size());
        REQUIRE(d.replies.size() == 1);
        CHECK(decode_invariant(line + kGD) == d.events);
    }
    SECTION("a line of exactly kMaxLineBytes is not oversize") {
        const std::string line = std::string(Decoder::kMaxLineBytes, 'A') + "\n";
        const Decoded d = decode_all(line + kGD);
        REQUIRE(d.errors.size() == 1);
        CHECK(d.errors[0].kind == DecodeErrorKind::unexpected_echo);
        CHECK(d.errors[0].discarded_bytes == line.size());
    }
    SECTION("in an info reply") {
        const std::string block = "VV\n00P\nVEND:" + std::string(200, 'x') + ";[\n\n";
        const Decoded d = decode_all(block + kGD);
        REQUIRE(d.errors.size() == 1);
        CHECK(d.errors[0].kind == DecodeErrorKind::oversize_line);
        CHECK(d.errors[0].discarded_bytes == block.size());
    }
}

TEST_CASE("truncated blocks", "[scip][decoder]") {
    SECTION("the empty line arrives before all data lines") {
        std::string block = me_full_block(4);
        // Drop data lines 40..101: keep the echo, status, timestamp and 39 lines.
        std::size_t pos = 0;
        for (int i = 0; i < 3 + 39; ++i) pos = block.find('\n', pos) + 1;
        const std::string cut = block.substr(0, pos) + "\n";
        const Decoded d = decode_all(cut + kTM1);
        REQUIRE(d.errors.size() == 1);
        CHECK(d.errors[0].kind == DecodeErrorKind::truncated_block);
        CHECK(d.errors[0].command == Command::me);
        CHECK(d.errors[0].discarded_bytes == cut.size());
        REQUIRE(d.replies.size() == 1);
        CHECK(decode_invariant(cut + kTM1) == d.events);
    }
    SECTION("a dropped line in the middle") {
        std::string block = md_full_block(4);
        std::size_t pos = 0;
        for (int i = 0; i < 3 + 10; ++i) pos = block.find('\n', pos) + 1;
        block.erase(pos, 66);
        const Decoded d = decode_all(block + kTM1);
        REQUIRE(d.errors.size() == 1);
        // The short last line now arrives where a full one was expected, then the block ends.
        CHECK(d.errors[0].kind == DecodeErrorKind::truncated_block);
        CHECK(d.errors[0].discarded_bytes == block.size());
        REQUIRE(d.replies.size() == 1);
    }
    SECTION("no timestamp line") {
        const std::string block = "MD0000108001000\n99b\n\n";
        const Decoded d = decode_all(block + kTM1);
        REQUIRE(d.errors.size() == 1);
        CHECK(d.errors[0].kind == DecodeErrorKind::truncated_block);
        CHECK(d.errors[0].discarded_bytes == block.size());
    }
}

TEST_CASE("a lost empty line: the next block is not lost", "[scip][decoder]") {
    SECTION("echo arrives where a data line was expected") {
        std::string first = me_full_block(1, 1);
        std::size_t pos = 0;
        for (int i = 0; i < 3 + 60; ++i) pos = first.find('\n', pos) + 1;
        first.resize(pos);  // 60 data lines, then nothing: no empty line either
        const std::string second = me_full_block(2, 0);
        const std::string in = first + second;
        const auto events = decode_invariant(in);
        const Decoded d = decode_all(in);
        REQUIRE(d.errors.size() == 1);
        CHECK(d.errors[0].kind == DecodeErrorKind::truncated_block);
        CHECK(d.errors[0].echo == "ME0000108001001");
        CHECK(d.errors[0].discarded_bytes == first.size());
        REQUIRE(d.replies.size() == 1);
        CHECK(d.replies[0].echo == "ME0000108001000");
        CHECK(d.replies[0].ranges_mm == test_ranges(1081, 2));
    }
    SECTION("complete block, then the next echo instead of its empty line") {
        std::string first = me_full_block(1, 1);
        first.pop_back();
        const std::string in = first + me_full_block(2, 0);
        const Decoded d = decode_all(in);
        REQUIRE(d.errors.size() == 1);
        CHECK(d.errors[0].kind == DecodeErrorKind::truncated_block);
        CHECK(d.errors[0].discarded_bytes == first.size());
        REQUIRE(d.replies.size() == 1);
        CHECK(d.replies[0].ranges_mm == test_ranges(1081, 2));
        CHECK(decode_invariant(in) == d.events);
    }
    SECTION("acknowledgement without its empty line") {
        const std::string ack = "MD0540054201001\n00P\n";
        const Decoded d = decode_all(ack + kMDBlock);
        REQUIRE(d.errors.size() == 1);
        CHECK(d.errors[0].kind == DecodeErrorKind::truncated_block);
        CHECK(d.errors[0].discarded_bytes == ack.size());
        REQUIRE(d.replies.size() == 1);
        CHECK(d.replies[0].kind == ReplyKind::scan);
    }
    SECTION("info reply cut short by an echo") {
        const std::string vv = "VV\n00P\nVEND:Hokuyo Automatic Co.,Ltd.;[\n";
        const Decoded d = decode_all(vv + kPP);
        REQUIRE(d.errors.size() == 1);
        CHECK(d.errors[0].kind == DecodeErrorKind::truncated_block);
        CHECK(d.errors[0].discarded_bytes == vv.size());
        REQUIRE(d.replies.size() == 1);
        CHECK(d.replies[0].command == Command::pp);
    }
    SECTION("a damaged block that also lost its empty line") {
        std::string first = kMDBlock;
        first.replace(first.find("BI7@2"), 5, "BI7@3");
        first.pop_back();
        const Decoded d = decode_all(first + kMEBlock);
        REQUIRE(d.errors.size() == 1);
        CHECK(d.errors[0].kind == DecodeErrorKind::bad_checksum);
        CHECK(d.errors[0].discarded_bytes == first.size());
        REQUIRE(d.replies.size() == 1);
        CHECK(d.replies[0].command == Command::me);
    }
}

TEST_CASE("stray empty lines between blocks are ignored", "[scip][decoder]") {
    const Decoded d = decode_all("\n\n" + kTM1 + "\n" + kGD + "\n");
    CHECK(d.errors.empty());
    CHECK(d.replies.size() == 2);
}

TEST_CASE("steady-state decoding does not allocate", "[scip][decoder]") {
    if (!counts_allocations()) {
        WARN("allocation counting unavailable under a sanitizer");
        return;
    }
    std::string stream = status_block("ME0000108001000;t1", Status::of('0', '0'));
    for (std::uint32_t i = 0; i < 50; ++i) {
        std::string b = me_full_block(i);
        b.replace(0, 15, "ME0000108001000;t1");  // tagged echo
        stream += b;
    }
    for (std::uint32_t i = 0; i < 50; ++i) stream += md_full_block(i);
    for (const std::size_t chunk_bytes : {stream.size(), std::size_t{4096}, std::size_t{61}}) {
        CAPTURE(chunk_bytes);
        Decoder dec;
        std::size_t replies = 0;
        std::size_t allocations = 0;
        std::size_t first_pass_allocations = 0;
        for (int pass = 0; pass < 2; ++pass) {  // the first pass grows the buffers
            const std::size_t before = allocation_count();
            std::string_view rest = stream;
            while (!rest.empty()) {
                std::string_view chunk = rest.substr(0, chunk_bytes);
                rest.remove_prefix(chunk.size());
                while (!chunk.empty()) {
                    const auto r = dec.feed(chunk);
                    chunk.remove_prefix(r.consumed);
                    if (r.outcome == Decoder::Outcome::reply) ++replies;
                    if (r.outcome == Decoder::Outcome::error) FAIL(describe(dec.error()));
                }
            }
            allocations = allocation_count() - before;
            if (pass == 0) first_pass_allocations = allocations;
        }
        CHECK(first_pass_allocations > 0);  // the counter works
        CHECK(replies == 2 * 101);
        CHECK(allocations == 0);
    }
}

TEST_CASE("endless garbage keeps memory bounded and is still reported", "[scip][decoder]") {
    Decoder dec;
    // Warm up: the decoder's buffers reach their working size.
    (void)decode_with_chunks(me_full_block(1) + kVV, {4096}, &dec);

    SECTION("no LF at all") {
        const std::string chunk(4096, '\x07');
        const std::size_t before = live_heap_bytes();
        std::size_t peak = before;
        std::size_t errors = 0;
        std::size_t discarded = 0;
        const std::size_t total = 1024 * chunk.size();  // 4 MiB
        for (int i = 0; i < 1024; ++i) {
            std::string_view in = chunk;
            while (!in.empty()) {
                const auto r = dec.feed(in);
                in.remove_prefix(r.consumed);
                if (r.outcome == Decoder::Outcome::error) {
                    ++errors;
                    discarded += dec.error().discarded_bytes;
                    CHECK(dec.error().kind == DecodeErrorKind::oversize_line);
                }
                REQUIRE(r.outcome != Decoder::Outcome::reply);
            }
            peak = std::max(peak, live_heap_bytes());
        }
        CHECK(peak - before < 4096);
        // Reported every kMaxDiscardBytes, lagging by at most two pieces.
        CHECK(errors >= total / Decoder::kMaxDiscardBytes - 2);
        CHECK(discarded == errors * Decoder::kMaxDiscardBytes);
        // The decoder recovers as soon as a block arrives.
        const Decoded after = decode_with_chunks("\n" + kGD, {1000}, &dec);
        REQUIRE(after.replies.size() == 1);
        CHECK(after.replies[0].command == Command::gd);
    }
    SECTION("random bytes with LFs") {
        std::mt19937 rng(42);
        std::uniform_int_distribution<int> byte(0, 255);
        std::string chunk(1 << 16, '\0');
        const std::size_t before = live_heap_bytes();
        std::size_t peak = before;
        std::size_t discarded = 0;
        std::size_t fed = 0;
        for (int i = 0; i < 64; ++i) {
            for (auto& c : chunk) {
                const int b = byte(rng);
                // Drop empty lines and valid-looking statuses: garbage only.
                c = static_cast<char>(b % 16 == 0 ? '\n' : (b | 0x80));
            }
            fed += chunk.size();
            std::string_view in = chunk;
            while (!in.empty()) {
                const auto r = dec.feed(in);
                in.remove_prefix(r.consumed);
                REQUIRE(r.outcome != Decoder::Outcome::reply);
                if (r.outcome == Decoder::Outcome::error) discarded += dec.error().discarded_bytes;
            }
            peak = std::max(peak, live_heap_bytes());
        }
        CHECK(peak - before < 16384);
        // Every byte is accounted for, apart from what is still pending (less than one report).
        CHECK(discarded <= fed);
        CHECK(fed - discarded < Decoder::kMaxDiscardBytes + Decoder::kMaxLineBytes + 2);
        CHECK(discarded > fed / 2);
    }
    SECTION("an info block that never ends") {
        // Every line a valid KEY:VALUE;s, but no empty line: a stuck or hostile device.
        const std::string line = "A:B;" + std::string(1, checksum("A:B")) + "\n";
        std::string body;
        while (body.size() < 70000) body += line;
        const std::size_t before = live_heap_bytes();
        std::size_t peak = before;
        std::vector<DecodeError> errors;
        std::string_view in;
        const std::string head = "VV\n00P\n";
        for (std::string_view part : {std::string_view(head), std::string_view(body)}) {
            in = part;
            while (!in.empty()) {
                const auto r = dec.feed(in.substr(0, 512));
                in.remove_prefix(r.consumed);
                REQUIRE(r.outcome != Decoder::Outcome::reply);
                if (r.outcome == Decoder::Outcome::error) errors.push_back(dec.error());
                peak = std::max(peak, live_heap_bytes());
            }
        }
        CHECK(peak - before < 16384);
        REQUIRE(!errors.empty());
        CHECK(errors[0].kind == DecodeErrorKind::oversize_block);
        CHECK(errors[0].command == Command::vv);
        // The block is reported when it ends; the next block decodes.
        const Decoded after = decode_with_chunks("\n" + kGD, {1000}, &dec);
        CHECK(after.errors.size() == 1);
        REQUIRE(after.replies.size() == 1);
        CHECK(after.replies[0].command == Command::gd);
    }
}

TEST_CASE("buffered_bytes counts what a stream ending now would leave cut off", "[scip][decoder]") {
    // At every cut of a stream with replies, garbage, a damaged block and a scan: the bytes fed
    // are the delivered replies' bytes, the errors' discarded bytes and buffered_bytes().
    std::string bad = kMDBlock;
    bad.replace(bad.find("BI7@2"), 5, "BI7@3");
    const std::string me = me_full_block(2);
    const std::map<std::string, std::size_t> reply_bytes = {
        {"VV", kVV.size()}, {"GD0540054001", kGD.size()}, {"ME0000108001000", me.size()}, {"TM1", kTM1.size()}};
    const std::string in = kVV + "junk\n" + kGD + bad + me + kTM1;
    for (std::size_t cut = 0; cut <= in.size(); ++cut) {
        CAPTURE(cut);
        Decoder dec;
        std::size_t accounted = 0;
        std::string_view rest(in.data(), cut);
        while (!rest.empty()) {
            const auto r = dec.feed(rest);
            rest.remove_prefix(r.consumed);
            if (r.outcome == Decoder::Outcome::error) accounted += dec.error().discarded_bytes;
            if (r.outcome == Decoder::Outcome::reply) accounted += reply_bytes.at(dec.reply().echo);
        }
        CHECK(accounted + dec.buffered_bytes() == cut);
    }
    Decoder dec;
    (void)dec.feed(kGD.substr(0, 7));
    CHECK(dec.buffered_bytes() == 7);
    dec.reset();
    CHECK(dec.buffered_bytes() == 0);
}

TEST_CASE("reset drops a partial block", "[scip][decoder]") {
    Decoder dec;
    const std::string block = me_full_block(5);
    (void)decode_with_chunks(block.substr(0, 3000), {512}, &dec);
    dec.reset();
    const Decoded d = decode_with_chunks(kGD, {7}, &dec);
    CHECK(d.errors.empty());
    REQUIRE(d.replies.size() == 1);
    CHECK(d.replies[0].command == Command::gd);
    // Without the reset the tail would have been damage first.
    Decoder dec2;
    (void)decode_with_chunks(block.substr(0, 3000), {512}, &dec2);
    const Decoded d2 = decode_with_chunks(kGD, {7}, &dec2);
    CHECK(d2.errors.size() == 1);
}

TEST_CASE("chunking invariance over a stream with every kind of fault", "[scip][decoder]") {
    std::string in = "\n" + kVV + kPP + kII + "BM\n02R\n\n";
    in += status_block("ME0000108001000", Status::of('0', '0'));
    for (std::uint32_t i = 0; i < 12; ++i) {
        std::string b = me_full_block(i);
        switch (i % 6) {
            case 1: b[b.size() / 2] ^= 0x01; break;   // data checksum
            case 2: b = "\x13\xffjunk" + b; break;     // glued garbage
            case 3: b.pop_back(); break;               // lost empty line
            case 4: b.insert(b.size() / 3, std::string(300, 'x')); break;  // oversize line
            case 5: b = b.substr(0, b.find('\n', b.size() / 2) + 1) + "\n"; break;  // truncated
            default: break;
        }
        in += b;
    }
    in += std::string(200, '\xfe') + "\n\n" + kTM1 + "QT\n00P\n\n" + "RB\n0Ee\n\n";
    const Decoded whole = decode_all(in);
    const Decoded bytewise = decode_bytewise(in);
    CHECK(bytewise.events == whole.events);
    for (std::uint32_t seed = 10; seed < 20; ++seed) {
        CAPTURE(seed);
        CHECK(decode_random_chunks(in, seed, 1 + seed * 37).events == whole.events);
    }
    // And the sequence is the one intended.
    std::vector<std::string> kinds;
    for (const auto& e : whole.events) kinds.push_back(e.substr(0, e.find(" cmd=")));
    const std::vector<std::string> expected = {
        "reply info", "reply info", "reply info", "reply status", "reply status",
        "reply scan",                       // 0
        "error bad checksum",               // 1
        "error unexpected echo", "reply scan",  // 2
        "error truncated block",            // 3: lost empty line
        "error oversize line",              // 4
        "error truncated block",            // 5
        "reply scan",                       // 6
        "error bad checksum",               // 7
        "error unexpected echo", "reply scan",  // 8
        "error truncated block",            // 9
        "error oversize line",              // 10
        "error truncated block",            // 11
        "error oversize line",              // 200 bytes of 0xfe
        "reply time", "reply status", "reply status",
    };
    CHECK(kinds == expected);
}

TEST_CASE("error kinds have names", "[scip][decoder]") {
    CHECK(to_string(DecodeErrorKind::bad_checksum) == "bad checksum");
    CHECK(to_string(DecodeErrorKind::malformed_line) == "malformed line");
    CHECK(to_string(DecodeErrorKind::unexpected_echo) == "unexpected echo");
    CHECK(to_string(DecodeErrorKind::oversize_line) == "oversize line");
    CHECK(to_string(DecodeErrorKind::truncated_block) == "truncated block");
}

TEST_CASE("mutated streams: no crash, chunking-invariant, back in step after an empty line", "[scip][decoder]") {
    std::string clean = kVV + kMDAck + kMDBlock + kGD + kTM1 + kMEAck + kMEBlock + "RB\n0Ee\n\n";
    clean += scan_block("MS0000003001000", Status::of('9', '9'), 5, test_ranges(31, 1), {}, 2);
    clean += me_full_block(3);
    const std::string tail = kTM1 + kGD + me_full_block(8);
    const Decoded tail_only = decode_all(tail);
    REQUIRE(tail_only.replies.size() == 3);

    std::mt19937 rng(2024);
    for (int round = 0; round < 150; ++round) {
        CAPTURE(round);
        std::string in = clean;
        const int mutations = 1 + static_cast<int>(rng() % 6);
        for (int m = 0; m < mutations; ++m) {
            const std::size_t pos = rng() % in.size();
            switch (rng() % 5) {
                case 0: in[pos] = static_cast<char>(rng() & 0xFF); break;                 // corrupt a byte
                case 1: in.erase(pos, 1 + rng() % 80); break;                              // drop bytes
                case 2: in.insert(pos, std::string(1 + rng() % 300, static_cast<char>(rng() & 0xFF))); break;
                case 3: in.insert(pos, "\n"); break;                                       // split a line
                case 4: if (in[pos] == '\n') in.erase(pos, 1); break;                      // join lines
            }
        }
        in += "\n\n" + tail;
        const Decoded whole = decode_all(in);
        CHECK(decode_bytewise(in).events == whole.events);
        CHECK(decode_random_chunks(in, static_cast<std::uint32_t>(round), 300).events == whole.events);
        // The clean tail after the empty lines decodes exactly.
        REQUIRE(whole.events.size() >= 3);
        const std::vector<std::string> last3(whole.events.end() - 3, whole.events.end());
        CHECK(last3 == tail_only.events);
    }
}
