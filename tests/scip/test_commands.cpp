// Request encoders, tag validation, request parsing, status meanings and reply framing.
#include "scip_test_util.hpp"

#include <catch2/catch.hpp>

using namespace r2d::scip;
using namespace r2d::scip::test;

namespace {

std::string ok(const Encoded& e) {
    REQUIRE(std::holds_alternative<std::string>(e));
    return std::get<std::string>(e);
}
EncodeError err(const Encoded& e) {
    REQUIRE(std::holds_alternative<EncodeError>(e));
    return std::get<EncodeError>(e);
}

}  // namespace

TEST_CASE("every status line of the reference table", "[scip][commands]") {
    // §2.3 status-line table.
    const std::pair<const char*, const char*> rows[] = {
        {"00", "00P"}, {"99", "99b"}, {"01", "01Q"}, {"02", "02R"}, {"03", "03S"}, {"04", "04T"},
        {"05", "05U"}, {"06", "06V"}, {"07", "07W"}, {"10", "10Q"}, {"98", "98a"}, {"0A", "0Aa"},
        {"0B", "0Bb"}, {"0C", "0Cc"}, {"0D", "0Dd"}, {"0E", "0Ee"}, {"0F", "0Ff"}, {"0G", "0Gg"},
        {"0H", "0Hh"}, {"0I", "0Ii"}, {"0L", "0Ll"}, {"0M", "0Mm"},
    };
    for (const auto& [code, line] : rows) {
        CAPTURE(code);
        const Status st = Status::of(code[0], code[1]);
        std::string out;
        append_status_line(out, st);
        CHECK(out == std::string(line) + "\n");
        // And the decoder reads it back from a status reply.
        const Decoded d = decode_all(status_block("BM", st));
        REQUIRE(d.replies.size() == 1);
        CHECK(d.errors.empty());
        CHECK(d.replies[0].status == st);
        CHECK(d.replies[0].kind == ReplyKind::status);
    }
}

TEST_CASE("Status helpers", "[scip][commands]") {
    CHECK(Status::of('0', '0').accepted());
    CHECK_FALSE(Status::of('9', '9').accepted());
    CHECK(Status::of('9', '9').scan_data());
    CHECK(Status::of('2', '1').number() == 21);
    CHECK_FALSE(Status::of('0', 'E').number().has_value());
    CHECK(Status::of('0', 'E').text() == "0E");
}

TEST_CASE("status_meaning for every code per command", "[scip][commands]") {
    struct Row {
        Command command;
        const char* code;
        const char* meaning;
    };
    const Row rows[] = {
        // MD/MS/ME (spec p.11)
        {Command::md, "00", "accepted"},
        {Command::md, "01", "start step is not numeric"},
        {Command::md, "02", "end step is not numeric"},
        {Command::md, "03", "cluster count is not numeric"},
        {Command::md, "04", "end step is out of range"},
        {Command::md, "05", "end step is smaller than start step"},
        {Command::md, "06", "scan interval is not numeric"},
        {Command::md, "07", "number of scans is not numeric"},
        {Command::md, "21", "processing stopped to verify an error"},
        {Command::md, "49", "processing stopped to verify an error"},
        {Command::md, "50", "hardware trouble (laser, motor)"},
        {Command::md, "97", "hardware trouble (laser, motor)"},
        {Command::md, "98", "resumed after normal laser operation was confirmed"},
        {Command::md, "99", "scan data follows"},
        {Command::ms, "06", "scan interval is not numeric"},
        {Command::me, "07", "number of scans is not numeric"},
        {Command::me, "99", "scan data follows"},
        // GD/GS/GE (spec p.13)
        {Command::gd, "00", "accepted, scan data follows"},
        {Command::gd, "01", "start step is not numeric"},
        {Command::gd, "05", "end step is smaller than start step"},
        {Command::gd, "06", "unknown status"},
        {Command::gd, "10", "laser is off"},
        {Command::gs, "50", "hardware trouble (laser, motor)"},
        {Command::ge, "98", "hardware trouble (laser, motor)"},
        {Command::ge, "99", "unknown status"},
        // BM, TM, SS, CR, HS, DB
        {Command::bm, "00", "accepted"},
        {Command::bm, "01", "unable to control the laser due to malfunction"},
        {Command::bm, "02", "laser is already on"},
        {Command::tm0, "01", "invalid control code"},
        {Command::tm0, "02", "already in time-adjust mode"},
        {Command::tm2, "03", "not in time-adjust mode (TM2 before TM0)"},
        {Command::tm1, "04", "not in time-adjust mode (TM1 before TM0)"},
        {Command::ss, "01", "bit rate is not numeric"},
        {Command::ss, "02", "invalid bit rate"},
        {Command::ss, "03", "already at that bit rate"},
        {Command::ss, "04", "not compatible with the model"},
        {Command::cr, "01", "invalid speed parameter"},
        {Command::cr, "02", "speed out of range"},
        {Command::cr, "03", "already running at that speed"},
        {Command::cr, "04", "not compatible with the model"},
        {Command::hs, "01", "parameter error"},
        {Command::hs, "02", "already in that mode"},
        {Command::hs, "03", "not compatible with the model"},
        {Command::db, "01", "parameter error"},
        {Command::db, "02", "already in that mode"},
        {Command::db, "03", "already back to normal"},
        {Command::db, "04", "mode does not match the SCIP version"},
        {Command::db, "05", "physical malfunction"},
        // Commands without error codes of their own.
        {Command::qt, "00", "accepted"},
        {Command::qt, "01", "unknown status"},
        {Command::vv, "01", "unknown status"},
        {Command::rs, "10", "denied"},
        {Command::unknown, "00", "accepted"},
        // Codes common to every command (§4.11).
        {Command::unknown, "0A", "unable to create the transmission data or reply internally"},
        {Command::qt, "0B", "buffer shortage, or command repeated while already being processed"},
        {Command::md, "0C", "command with insufficient parameters (1) / command too short"},
        {Command::md, "0D", "undefined command (1) / command too long"},
        {Command::unknown, "0E", "undefined command (2)"},
        {Command::ss, "0F", "command with insufficient parameters (2) / not supported"},
        {Command::vv, "0G", "tag string longer than 16 characters"},
        {Command::bm, "0H", "tag string contains invalid characters"},
        {Command::pp, "0I", "sensor is in firmware-update mode"},
        {Command::ii, "0L", "sensor in abnormal state"},
        {Command::ii, "0M", "sensor unstable"},
        {Command::md, "0Z", "unknown status"},
        {Command::md, "Z0", "unknown status"},
    };
    for (const Row& row : rows) {
        CAPTURE(symbol(row.command), row.code);
        CHECK(status_meaning(row.command, Status::of(row.code[0], row.code[1])) == row.meaning);
    }
}

TEST_CASE("symbol and body_length of every command", "[scip][commands]") {
    struct Row {
        Command c;
        const char* symbol;
        std::size_t length;
    };
    const Row rows[] = {
        {Command::scip20, "SCIP2.0", 7}, {Command::vv, "VV", 2},   {Command::pp, "PP", 2},
        {Command::ii, "II", 2},          {Command::bm, "BM", 2},   {Command::qt, "QT", 2},
        {Command::rs, "RS", 2},          {Command::rt, "RT", 2},   {Command::tm0, "TM0", 3},
        {Command::tm1, "TM1", 3},        {Command::tm2, "TM2", 3}, {Command::ss, "SS", 8},
        {Command::cr, "CR", 4},          {Command::hs, "HS", 3},   {Command::db, "DB", 4},
        {Command::md, "MD", 15},         {Command::ms, "MS", 15},  {Command::me, "ME", 15},
        {Command::gd, "GD", 12},         {Command::gs, "GS", 12},  {Command::ge, "GE", 12},
        {Command::unknown, "", 0},
    };
    for (const Row& row : rows) {
        CHECK(symbol(row.c) == row.symbol);
        CHECK(body_length(row.c) == row.length);
    }
}

TEST_CASE("validate_tag", "[scip][commands]") {
    CHECK_FALSE(validate_tag("").has_value());
    CHECK_FALSE(validate_tag("abcXYZ019 ._+@").has_value());
    CHECK_FALSE(validate_tag("0123456789abcdef").has_value());  // 16
    CHECK(validate_tag("0123456789abcdefg") == EncodeError::tag_too_long);
    for (const char* bad : {";", ":", "\n", "\r", "-", "a/b", "tag!", "\x80", "\t"}) {
        CAPTURE(bad);
        CHECK(validate_tag(bad) == EncodeError::tag_invalid_char);
    }
}

TEST_CASE("encoders produce the exact request bytes", "[scip][commands]") {
    struct Row {
        Encoded encoded;
        const char* bytes;
    };
    auto scan = [](Command c, std::uint16_t start, std::uint16_t end, std::uint8_t cluster, std::uint8_t interval,
                   std::uint8_t count, std::string tag = {}) {
        ScanRequest r;
        r.command = c;
        r.start_step = start;
        r.end_step = end;
        r.cluster = cluster;
        r.interval = interval;
        r.count = count;
        r.tag = std::move(tag);
        return encode_scan(r);
    };
    const Row rows[] = {
        {encode_simple(Command::scip20), "SCIP2.0\n"},
        {encode_simple(Command::vv), "VV\n"},
        {encode_simple(Command::pp), "PP\n"},
        {encode_simple(Command::ii), "II\n"},
        {encode_simple(Command::bm), "BM\n"},
        {encode_simple(Command::qt), "QT\n"},
        {encode_simple(Command::rs), "RS\n"},
        {encode_simple(Command::rt), "RT\n"},
        {encode_simple(Command::tm0), "TM0\n"},
        {encode_simple(Command::tm1), "TM1\n"},
        {encode_simple(Command::tm2), "TM2\n"},
        {encode_simple(Command::qt, "stop 1"), "QT;stop 1\n"},
        {encode_simple(Command::vv, "0123456789abcdef"), "VV;0123456789abcdef\n"},
        {scan(Command::md, 0, 1080, 1, 0, 0), "MD0000108001000\n"},
        {scan(Command::md, 540, 542, 1, 0, 1), "MD0540054201001\n"},
        {scan(Command::me, 0, 1080, 1, 1, 1), "ME0000108001101\n"},
        {scan(Command::ms, 44, 725, 99, 9, 99), "MS0044072599999\n"},
        {scan(Command::md, 0, 1080, 0, 0, 0), "MD0000108000000\n"},
        {scan(Command::gd, 540, 540, 1, 7, 7), "GD0540054001\n"},  // interval/count ignored
        {scan(Command::gs, 0, 9999, 10, 0, 0), "GS0000999910\n"},
        {scan(Command::ge, 0, 1080, 1, 0, 0, "a.b"), "GE0000108001;a.b\n"},
        {scan(Command::me, 0, 1080, 1, 0, 0, "scan@1"), "ME0000108001000;scan@1\n"},
        {encode_ss(115200), "SS115200\n"},
        {encode_ss(19200), "SS019200\n"},
        {encode_ss(0, "x"), "SS000000;x\n"},
        {encode_ss(999999), "SS999999\n"},
        {encode_cr(0), "CR00\n"},
        {encode_cr(99), "CR99\n"},
        {encode_cr(5, "m"), "CR05;m\n"},
        {encode_hs(0), "HS0\n"},
        {encode_hs(1, "hi"), "HS1;hi\n"},
        {encode_db(2), "DB02\n"},
        {encode_db(10), "DB10\n"},
    };
    for (const Row& row : rows) CHECK(ok(row.encoded) == row.bytes);
}

TEST_CASE("encoders refuse what the sensor cannot take", "[scip][commands]") {
    ScanRequest r;
    r.command = Command::md;
    r.start_step = 10;
    r.end_step = 9;
    CHECK(err(encode_scan(r)) == EncodeError::step_out_of_range);
    r.start_step = 0;
    r.end_step = 10000;
    CHECK(err(encode_scan(r)) == EncodeError::step_out_of_range);
    r.end_step = 1080;
    r.cluster = 100;
    CHECK(err(encode_scan(r)) == EncodeError::cluster_out_of_range);
    r.cluster = 1;
    r.interval = 10;
    CHECK(err(encode_scan(r)) == EncodeError::interval_out_of_range);
    r.interval = 0;
    r.count = 100;
    CHECK(err(encode_scan(r)) == EncodeError::count_out_of_range);
    r.count = 0;
    r.tag = "0123456789abcdefg";
    CHECK(err(encode_scan(r)) == EncodeError::tag_too_long);
    r.tag = "bad;tag";
    CHECK(err(encode_scan(r)) == EncodeError::tag_invalid_char);
    r.tag.clear();
    r.command = Command::bm;
    CHECK(err(encode_scan(r)) == EncodeError::bad_parameter);

    CHECK(err(encode_simple(Command::md)) == EncodeError::bad_parameter);
    CHECK(err(encode_simple(Command::unknown)) == EncodeError::bad_parameter);
    CHECK(err(encode_simple(Command::qt, "0123456789abcdefg")) == EncodeError::tag_too_long);
    CHECK(err(encode_simple(Command::qt, "a\nb")) == EncodeError::tag_invalid_char);
    CHECK(err(encode_ss(1000000)) == EncodeError::bad_parameter);
    CHECK(err(encode_ss(115200, "x-y")) == EncodeError::tag_invalid_char);
    CHECK(err(encode_cr(100)) == EncodeError::bad_parameter);
    CHECK(err(encode_hs(10)) == EncodeError::bad_parameter);
    CHECK(err(encode_db(100)) == EncodeError::bad_parameter);
    CHECK(to_string(EncodeError::tag_too_long) == "tag longer than 16 characters");
}

TEST_CASE("parse_request splits commands, parameters and tags", "[scip][commands]") {
    SECTION("continuous scan with tag") {
        const ParsedRequest p = parse_request("ME0044072503105;my tag");
        CHECK(p.command == Command::me);
        CHECK(p.body == "ME0044072503105");
        CHECK(p.tag == "my tag");
        CHECK(p.has_tag);
        REQUIRE(p.scan.has_value());
        CHECK(p.scan->command == Command::me);
        CHECK(p.scan->start_step == 44);
        CHECK(p.scan->end_step == 725);
        CHECK(p.scan->cluster == 3);
        CHECK(p.scan->interval == 1);
        CHECK(p.scan->count == 5);
        CHECK(p.scan->tag == "my tag");
    }
    SECTION("single scan") {
        const ParsedRequest p = parse_request("GS0000108002");
        CHECK(p.command == Command::gs);
        CHECK_FALSE(p.has_tag);
        REQUIRE(p.scan.has_value());
        CHECK(p.scan->end_step == 1080);
        CHECK(p.scan->cluster == 2);
        CHECK(p.scan->interval == 0);
        CHECK(p.scan->count == 0);
    }
    SECTION("numeric parameters") {
        CHECK(parse_request("SS115200").number == 115200u);
        CHECK(parse_request("CR05").number == 5u);
        CHECK(parse_request("HS1;t").number == 1u);
        CHECK(parse_request("DB10").number == 10u);
        CHECK_FALSE(parse_request("SS11520x").number.has_value());
        CHECK_FALSE(parse_request("CR5").number.has_value());
    }
    SECTION("empty tag") {
        const ParsedRequest p = parse_request("BM;");
        CHECK(p.command == Command::bm);
        CHECK(p.has_tag);
        CHECK(p.tag.empty());
        CHECK(p.body == "BM");
    }
    SECTION("malformed parameters keep the command, leave scan empty") {
        const ParsedRequest p = parse_request("MD00001080010x0");
        CHECK(p.command == Command::md);
        CHECK_FALSE(p.scan.has_value());
        CHECK_FALSE(parse_request("MD000010800100").scan.has_value());  // 14 characters
        CHECK_FALSE(parse_request("MD00001080010000").scan.has_value());  // 16 characters
    }
    SECTION("symbols") {
        const std::pair<const char*, Command> rows[] = {
            {"SCIP2.0", Command::scip20}, {"VV", Command::vv},   {"PP", Command::pp},   {"II", Command::ii},
            {"BM", Command::bm},          {"QT", Command::qt},   {"RS", Command::rs},   {"RT", Command::rt},
            {"TM0", Command::tm0},        {"TM1", Command::tm1}, {"TM2", Command::tm2}, {"RB", Command::unknown},
            {"TM3", Command::unknown},    {"", Command::unknown}, {"%SL", Command::unknown},
            {"SCIP1.1", Command::unknown}, {"qt", Command::unknown},
        };
        for (const auto& [line, command] : rows) {
            CAPTURE(line);
            CHECK(parse_request(line).command == command);
        }
    }
}

TEST_CASE("reply framing helpers", "[scip][commands]") {
    std::string out;
    append_info_line(out, "DMIN", "23");
    append_info_line(out, "SERI", "00903971");
    append_info_line(out, "VEND", "Hokuyo Automatic Co.,Ltd.");
    CHECK(out == "DMIN:23;7\nSERI:00903971;:\nVEND:Hokuyo Automatic Co.,Ltd.;[\n");

    out.clear();
    append_timestamp_line(out, 4821456);
    append_timestamp_line(out, (1u << 24) + 5);  // only 24 bits are sent
    CHECK(out == "BI7@2\n0005" + std::string(1, checksum("0005")) + "\n");

    out.clear();
    append_data_lines(out, std::vector<std::uint32_t>{1234, 1240, 1}, {}, 3);
    CHECK(out == "0CB0CH0011\n");
    out.clear();
    append_data_lines(out, std::vector<std::uint32_t>{1234, 1240}, std::vector<std::uint32_t>{5000, 4990}, 3);
    CHECK(out == "0CB1>80CH1=nc\n");
    out.clear();
    append_data_lines(out, std::vector<std::uint32_t>{1234, 4095}, {}, 2);
    CHECK(out == "CBoo" + std::string(1, checksum("CBoo")) + "\n");

    CHECK(data_block_echo("ME0000108001101", 0) == "ME0000108001100");
    CHECK(data_block_echo("MD0000108001099", 42) == "MD0000108001042");
    CHECK(data_block_echo("MD0000108001099;tag", 7) == "MD0000108001007;tag");
    CHECK(data_block_echo("MD0000108001099", 150) == "MD0000108001099");  // clamped to 99
}
