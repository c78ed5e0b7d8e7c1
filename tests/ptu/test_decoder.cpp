// The PTU-D48E reply decoder: every reply and error text of the reference (§2.5, §2.6) in
// terse and verbose form, echo on and off, CR / LF / space delimiters; the wire captures the
// clients quote; reset pieces, limit events, banners, garbage and chunking invariance.
#include "ptu_test_util.hpp"

#include <catch2/catch.hpp>

using namespace r2d::ptu;
using namespace r2d::ptu::test;

namespace {

constexpr Delimiter kDelimiters[] = {Delimiter::space, Delimiter::cr, Delimiter::lf};

/// One query and its reply text (after "* "), with the typed value it must give.
struct ValueRow {
    const char* token;
    const char* text;
    bool verbose;
    std::optional<std::int64_t> position_counts;
    std::optional<std::int64_t> speed_pos_per_s;
    std::optional<std::int64_t> acceleration_pos_per_s2;
    std::optional<double> resolution_arcsec_per_position;
};

// §2.5 verbose texts, and the terse forms PANTHYR quotes.
const ValueRow kValueRows[] = {
    {"PP", "Current Pan position is 2000", true, 2000, {}, {}, {}},
    {"PP", "Current Pan position is -2500", true, -2500, {}, {}, {}},
    {"pp", "Current pan position is 0", true, 0, {}, {}, {}},  // D46-UM lower case
    {"TP", "Current Tilt position is -907", true, -907, {}, {}, {}},
    {"PO", "Target Pan position is 2000", true, 2000, {}, {}, {}},
    {"TO", "Target Tilt position is 2000", true, 2000, {}, {}, {}},
    {"PO", "Current Pan position is 1000", true, 1000, {}, {}, {}},  // older manuals' PO wording
    {"PS", "Target Pan speed is 1000 positions/sec", true, {}, 1000, {}, {}},
    {"TS", "Target Tilt speed is 1000 positions/sec", true, {}, 1000, {}, {}},
    {"PD", "Current Pan speed is 450 positions/sec", true, {}, 450, {}, {}},
    {"TD", "Current Tilt speed is -450 positions/sec", true, {}, -450, {}, {}},
    {"PA", "Pan acceleration is 2000 positions/sec^2", true, {}, {}, 2000, {}},
    {"PA", "Pan acceleration is 1500 positions/sec/sec", true, {}, {}, 1500, {}},
    {"TA", "Tilt acceleration is 3000", true, {}, {}, 3000, {}},
    {"PB", "Current Pan base speed is 1000 positions/sec", true, {}, 1000, {}, {}},
    {"TB", "Base Tilt speed is 500 positions/sec", true, {}, 500, {}, {}},  // TPENG older firmware
    {"PU", "Maximum Pan speed is 12000 positions/sec", true, {}, 12000, {}, {}},
    {"TU", "Maximum Tilt speed is 1985 positions/sec", true, {}, 1985, {}, {}},
    {"PL", "Minimum Pan speed is 31 positions/sec", true, {}, 31, {}, {}},
    {"TL", "Minimum Tilt speed is 0 positions/sec", true, {}, 0, {}, {}},
    {"PN", "Minimum Pan position is -3090", true, -3090, {}, {}, {}},
    {"PX", "Maximum Pan position is 3090", true, 3090, {}, {}, {}},
    {"TN", "Minimum Tilt position is -907", true, -907, {}, {}, {}},
    {"TX", "Maximum Tilt position is 604", true, 604, {}, {}, {}},
    {"PNU", "Minimum Pan position is -27067", true, -27067, {}, {}, {}},
    {"PXU", "Maximum Pan position is 27067", true, 27067, {}, {}, {}},
    {"TNU", "Minimum Tilt position is -27999", true, -27999, {}, {}, {}},
    {"TXU", "Maximum Tilt position is 9333", true, 9333, {}, {}, {}},
    {"PR", "23.142857 seconds arc per position", true, {}, {}, {}, 23.142857},
    {"TR", "11.571429 seconds arc per position", true, {}, {}, {}, 11.571429},
    {"PR", "92.5714 seconds arc per position", true, {}, {}, {}, 92.5714},
    {"PR", "185.142857 seconds arc per position", true, {}, {}, {}, 185.142857},
    // Terse.
    {"PP", "14000", false, 14000, {}, {}, {}},
    {"TP", "-13999", false, -13999, {}, {}, {}},
    {"PO", "-2500", false, -2500, {}, {}, {}},
    {"PS", "4000", false, {}, 4000, {}, {}},
    {"PS", "-4000", false, {}, -4000, {}, {}},  // signed velocity in CV
    {"PD", "0", false, {}, 0, {}, {}},
    {"PA", "3000", false, {}, {}, 3000, {}},
    {"PB", "1000", false, {}, 1000, {}, {}},
    {"PU", "4000", false, {}, 4000, {}, {}},
    {"TL", "31", false, {}, 31, {}, {}},
    {"PX", "27067", false, 27067, {}, {}, {}},
    {"TNU", "-27999", false, -27999, {}, {}, {}},
    {"PR", "23.142857", false, {}, {}, {}, 23.142857},
    {"TR", "11.571429", false, {}, {}, {}, 11.571429},
    {"PP", "5000000000", false, 5000000000, {}, {}, {}},  // unbounded count under PCE
};

Reply single_reply(std::string_view sent, const std::string& bytes) {
    const Decoded d = decode_invariant(sent, bytes);
    INFO(bytes);
    REQUIRE(d.outcomes.size() == 1);
    REQUIRE(d.replies.size() == 1);
    return d.replies[0];
}

}  // namespace

TEST_CASE("every query reply text, terse and verbose, echo on and off, every delimiter", "[ptu][decoder]") {
    for (const auto& row : kValueRows) {
        for (const Delimiter d : kDelimiters) {
            for (const bool echo : {false, true}) {
                const std::string sent = std::string(row.token) + delimiter_bytes(d);
                const std::string bytes = wire(row.token, d, echo, std::string("* ") + row.text);
                CAPTURE(row.token, row.text, static_cast<int>(d), echo);
                const Reply r = single_reply(sent, bytes);
                CHECK(r.kind == ReplyKind::value);
                CHECK(r.solicited);
                CHECK(r.echoed == echo);
                CHECK(r.request.text == row.token);
                CHECK(r.text == row.text);
                CHECK(r.verbose == row.verbose);
                CHECK(r.position_counts == row.position_counts);
                CHECK(r.speed_pos_per_s == row.speed_pos_per_s);
                CHECK(r.acceleration_pos_per_s2 == row.acceleration_pos_per_s2);
                CHECK(r.resolution_arcsec_per_position == row.resolution_arcsec_per_position);
                CHECK(r.error.error == DeviceError::none);
            }
        }
    }
}

TEST_CASE("mode queries: L, E, F, C, PC, W, V, O", "[ptu][decoder]") {
    struct Row {
        const char* token;
        const char* text;
        std::string expect;  ///< the typed field, printed
    };
    auto lim = [](LimitMode m) { return "lim=" + std::to_string(static_cast<int>(m)); };
    auto ctl = [](ControlMode m) { return "ctl=" + std::to_string(static_cast<int>(m)); };
    auto fb = [](Feedback m) { return "fb=" + std::to_string(static_cast<int>(m)); };
    auto step = [](StepMode m) { return "step=" + std::to_string(static_cast<int>(m)); };
    const Row rows[] = {
        {"L", "Limit bounds are ENABLED (soft limits enabled)", lim(LimitMode::factory)},
        {"L", "Limit bounds are DISABLED (hard limits only: use care)", lim(LimitMode::disabled)},
        {"L", "Limit bounds are user defined", lim(LimitMode::user)},  // wording unverified
        {"E", "Echoing ON", "echo_on=true"},
        {"E", "Echoing OFF", "echo_on=false"},
        {"F", "ASCII verbose mode", fb(Feedback::verbose)},
        {"F", "ASCII terse mode", fb(Feedback::terse)},
        {"C", "Independent speed control mode", ctl(ControlMode::independent)},
        {"C", "independent (default) speed control mode", ctl(ControlMode::independent)},
        {"C", "Pure velocity speed control mode", ctl(ControlMode::velocity)},  // wording unverified
        {"PC", "Continuous pan rotation ENABLED", "pc=true"},                    // wording unverified
        {"PC", "Continuous pan rotation DISABLED", "pc=false"},
        {"WP", "Pan in Eighth step mode", step(StepMode::eighth)},               // wording unverified
        {"WT", "Tilt in Auto step mode", step(StepMode::automatic)},
        {"WP", "F", step(StepMode::full)},
        {"WT", "Q", step(StepMode::quarter)},
        {"WP", "Pan in Half step mode", step(StepMode::half)},
        {"V", "Pan-Tilt Controller v2.12.1d1(C14/E), (C)2003 Directed Perception, Inc., All Rights Reserved", "ver"},
        {"V", "Pan-Tilt Controller v2.13.4r0(D48-C14/E), (C)2009 Directed Perception, Inc,All Rights Reserved", "ver"},
        {"V", "Pan-Tilt Controller v3.5.2, (C)2010-2022 Teledyne FLIR", "ver"},
        {"O", "13.2,99,97,104", "O=13.200000/99"},
        {"O", "Input 30 VDC @ 86 degF", "O=30.000000/86"},
    };
    for (const auto& row : rows) {
        for (const Delimiter d : kDelimiters) {
            for (const bool echo : {false, true}) {
                CAPTURE(row.token, row.text, static_cast<int>(d), echo);
                const Reply r =
                    single_reply(std::string(row.token) + delimiter_bytes(d), wire(row.token, d, echo, std::string("* ") + row.text));
                CHECK(r.kind == ReplyKind::value);
                CHECK(r.echoed == echo);
                CHECK(r.text == row.text);
                if (row.expect != "ver") CHECK(describe(r).find(" " + row.expect) != std::string::npos);
            }
        }
    }
    const Reply o = single_reply("O ", "* 13.2,99,97,104\r\n");
    REQUIRE(o.unit_status);
    CHECK(o.unit_status->supply_voltage_v == 13.2);
    CHECK(o.unit_status->head_temperature_degf == 99);
    CHECK(o.unit_status->pan_motor_temperature_degf == 97);
    CHECK(o.unit_status->tilt_motor_temperature_degf == 104);
    const Reply o46 = single_reply("O ", "* Input 30 VDC @ 86 degF\r\n");
    REQUIRE(o46.unit_status);
    CHECK(o46.unit_status->supply_voltage_v == 30.0);
    CHECK(o46.unit_status->head_temperature_degf == 86);
    CHECK_FALSE(o46.unit_status->pan_motor_temperature_degf.has_value());
}

TEST_CASE("every error text of §2.6 is typed, echo on and off, every delimiter", "[ptu][decoder]") {
    struct Row {
        const char* token;
        const char* text;
        DeviceError error;
        std::optional<Axis> axis;
        std::optional<std::int64_t> bound;
    };
    const Row rows[] = {
        {"PP3200", "Maximum allowable Pan position is 3090", DeviceError::max_position, Axis::pan, 3090},
        {"pp4000", "Maximum allowable Pan position is 3091", DeviceError::max_position, Axis::pan, 3091},
        {"pp-4000", "Minimum allowable Pan position is -3090", DeviceError::min_position, Axis::pan, -3090},
        {"tp900", "Maximum allowable Tilt position is 601", DeviceError::max_position, Axis::tilt, 601},
        {"tp-1900", "Minimum allowable Tilt position is -903", DeviceError::min_position, Axis::tilt, -903},
        {"PS2000", "Pan speed cannot exceed 1985 positions/sec", DeviceError::max_speed, Axis::pan, 1985},
        {"TS5000", "Tilt speed cannot exceed 4002 pos/sec", DeviceError::max_speed, Axis::tilt, 4002},
        {"PS700", "Pan speed cannot exceed 600 pos/sec", DeviceError::max_speed, Axis::pan, 600},
        {"PL20", "Motor speed cannot be less than 31 pos/sec", DeviceError::min_speed, std::nullopt, 31},
        {"XYZ", "Illegal Command Entered", DeviceError::illegal_command, std::nullopt, std::nullopt},
        {"POS", "Illegal argument", DeviceError::illegal_argument, std::nullopt, std::nullopt},
        {"PP", "Something unheard of", DeviceError::other, std::nullopt, std::nullopt},
    };
    for (const auto& row : rows) {
        for (const Delimiter d : kDelimiters) {
            for (const bool echo : {false, true}) {
                CAPTURE(row.token, row.text, static_cast<int>(d), echo);
                const Reply r = single_reply(std::string(row.token) + delimiter_bytes(d),
                                             wire(row.token, d, echo, std::string("! ") + row.text));
                CHECK(r.kind == ReplyKind::error);
                CHECK(r.solicited);
                CHECK(r.echoed == echo);
                CHECK(r.request.text == row.token);
                CHECK(r.text == row.text);
                CHECK(r.error.error == row.error);
                CHECK(r.error.axis == row.axis);
                CHECK(r.error.bound == row.bound);
            }
        }
    }
    CHECK(classify_error("maximum allowable tilt position is 9333").error == DeviceError::max_position);
    CHECK(classify_error("").error == DeviceError::other);
}

TEST_CASE("set commands: bare * in every framing", "[ptu][decoder]") {
    for (const char* token : {"PP14000", "TP-13999", "PS4000", "PA3000", "ED", "FT", "CI", "LE", "LD", "LU", "PCE", "PCD",
                              "CV", "A", "H", "HP", "I", "S", "WPA", "WTA", "CEC", "PHL", "RD", "TNU-27999"}) {
        for (const Delimiter d : kDelimiters) {
            for (const bool echo : {false, true}) {
                CAPTURE(token, static_cast<int>(d), echo);
                const Reply r = single_reply(std::string(token) + delimiter_bytes(d), wire(token, d, echo, "*"));
                CHECK(r.kind == ReplyKind::ok);
                CHECK(r.text.empty());
                CHECK(r.echoed == echo);
                CHECK(r.request.text == token);
            }
        }
    }
}

TEST_CASE("PANTHYR's D48E captures after a CR delimiter", "[ptu][decoder]") {
    {
        const Reply r = single_reply("PCE\r", "\n*\r\n");
        CHECK(r.kind == ReplyKind::ok);
        CHECK(r.request.command == Command::pce);
    }
    {
        const Reply r = single_reply("PR\r", "\n* 23.142857\r\n");
        CHECK(r.resolution_arcsec_per_position == 23.142857);
        CHECK_FALSE(r.verbose);
    }
    {
        const Reply r = single_reply("XX\r", "\n! Illegal Command Entered\r\n");
        CHECK(r.error.error == DeviceError::illegal_command);
        CHECK(r.request.command == Command::unknown);
    }
    {
        const Reply r = single_reply("RT\r", "\n!T!T*\r\n");
        CHECK(r.kind == ReplyKind::ok);
        CHECK(r.request.command == Command::rt);
        CHECK(r.limit_hits == std::vector<Axis>{Axis::tilt, Axis::tilt});
    }
}

TEST_CASE("reset replies carry their limit pieces", "[ptu][decoder]") {
    const Reply r = single_reply("R ", "!T!T!P!P*\r\n");
    CHECK(r.limit_hits == std::vector<Axis>{Axis::tilt, Axis::tilt, Axis::pan, Axis::pan});
    const Reply miro = single_reply("R ", "R !T!T!P!P*\r\n");  // MIRO: with echo
    CHECK(miro.echoed);
    CHECK(miro.limit_hits.size() == 4);
    const Reply rs = single_reply("RS\r", "RS\r\n!T!T!P!P*\r\n");
    CHECK(rs.echoed);
    CHECK(rs.limit_hits.size() == 4);
    const Reply rp = single_reply("rp\n", "!P!P*\r\n");
    CHECK(rp.limit_hits == std::vector<Axis>{Axis::pan, Axis::pan});
    // Outside a reset the same pieces are limit events.
    const Decoded d = decode_invariant("PP ", "!P!T\r\n* 5\r\n");
    REQUIRE(d.outcomes.size() == 3);
    CHECK(d.events.at(0).kind == EventKind::pan_limit);
    CHECK(d.events.at(1).kind == EventKind::tilt_limit);
    CHECK(d.replies.at(0).position_counts == 5);
    CHECK(d.replies.at(0).limit_hits.empty());
}

TEST_CASE("the clients' echo captures", "[ptu][decoder]") {
    {
        Decoder dec;
        const Decoded d = decode("E ", "E * Echoing ON\r\n", 0, &dec);  // HMORRIS
        REQUIRE(d.replies.size() == 1);
        CHECK(d.replies[0].echoed);
        CHECK(d.replies[0].echo_on == true);
        CHECK(dec.echo_mode() == EchoMode::on);
    }
    {
        const Reply r = single_reply("PP100 ", "PP100 *\r\n");  // FLIR5
        CHECK(r.echoed);
        CHECK(r.kind == ReplyKind::ok);
    }
    {
        // D46-UM 4.5.3: "PP * 22", "ED *", then PP no longer echoed.
        Decoder dec;
        const Decoded d = decode("PP ED PP ", "PP * 22\r\nED *\r\n* 22\r\n", 0, &dec);
        REQUIRE(d.replies.size() == 3);
        CHECK(d.replies[0].echoed);
        CHECK(d.replies[0].position_counts == 22);
        CHECK(d.replies[1].request.command == Command::ed);
        CHECK(d.replies[1].echoed);
        CHECK_FALSE(d.replies[2].echoed);
        CHECK(d.replies[2].position_counts == 22);
        CHECK(dec.echo_mode() == EchoMode::off);
        CHECK(dec.expected_count() == 0);
    }
    {
        // D46-UM 4.5.4 feedback example, echo on.
        Decoder dec;
        const Decoded d = decode("FV PP FT PP F ",
                                 "FV *\r\nPP * Current pan position is 0\r\nFT *\r\nPP * 0\r\nF * ASCII terse mode\r\n", 0,
                                 &dec);
        REQUIRE(d.replies.size() == 5);
        CHECK(d.replies[1].verbose);
        CHECK(d.replies[1].position_counts == 0);
        CHECK_FALSE(d.replies[3].verbose);
        CHECK(d.replies[4].feedback == Feedback::terse);
        CHECK(dec.feedback_mode() == Feedback::terse);
        for (const auto& r : d.replies) CHECK(r.echoed);
    }
    {
        // ROS init: several commands in one write, echo already off.
        const Decoded d = decode_invariant("ft ed ci ", "*\r\n*\r\n*\r\n");
        REQUIRE(d.replies.size() == 3);
        CHECK(d.replies[0].request.command == Command::ft);
        CHECK(d.replies[1].request.command == Command::ed);
        CHECK(d.replies[2].request.command == Command::ci);
    }
    {
        // Factory echo on: the first commands of an init are echoed until ED takes effect.
        const Decoded d = decode_invariant("FT ED CI ", "FT *\r\nED *\r\n*\r\n");
        REQUIRE(d.replies.size() == 3);
        CHECK(d.replies[0].echoed);
        CHECK(d.replies[1].echoed);
        CHECK_FALSE(d.replies[2].echoed);
    }
    {
        // An echo in another letter case than sent is still the echo.
        const Reply r = single_reply("pp ", "PP * 7\r\n");
        CHECK(r.echoed);
        CHECK(r.position_counts == 7);
    }
}

TEST_CASE("async limit events interleaved with replies", "[ptu][decoder]") {
    const std::string stream =
        "* Current Pan position is 3090\r\n"
        "!P\r\n"
        "PS * Target Pan speed is 1000 positions/sec\r\n"
        "!T"
        "\n* 0\r\n"
        "!T\r\n!P\r\n";
    const Decoded d = decode_invariant("PP PS TD\r", stream);
    REQUIRE(d.outcomes.size() == 7);
    CHECK(d.replies.at(0).position_counts == 3090);
    CHECK(d.events.at(0).kind == EventKind::pan_limit);
    CHECK(d.replies.at(1).speed_pos_per_s == 1000);
    CHECK(d.replies.at(1).echoed);
    CHECK(d.events.at(1).kind == EventKind::tilt_limit);
    CHECK(d.replies.at(2).speed_pos_per_s == 0);
    CHECK(d.replies.at(2).request.command == Command::td);
    CHECK(d.events.at(2).kind == EventKind::tilt_limit);
    CHECK(d.events.at(3).kind == EventKind::pan_limit);
    CHECK(d.outcomes[1].rfind("event pan_limit", 0) == 0);
    CHECK(d.outcomes[3].rfind("event tilt_limit", 0) == 0);
}

TEST_CASE("banner and power-up text are reported without losing sync", "[ptu][decoder]") {
    const std::string banner =
        "PAN-TILT CONTROLLER v3.5.2 (C)2010-2022 Teledyne FLIR\r\n"
        "Serial number 12345, model PTU-D48E\r\n"
        "Initializing...\r\n";
    // The driver sends ED while the last of the banner is still arriving.
    const Decoded d = decode_invariant("ED ", banner + "ED *\r\n");
    REQUIRE(d.outcomes.size() == 4);
    CHECK(d.events.at(0).kind == EventKind::banner);
    CHECK(d.events.at(0).text == "PAN-TILT CONTROLLER v3.5.2 (C)2010-2022 Teledyne FLIR");
    CHECK(d.events.at(1).kind == EventKind::text);
    CHECK(d.events.at(1).text == "Serial number 12345, model PTU-D48E");
    CHECK(d.events.at(2).kind == EventKind::banner);
    CHECK(d.events.at(2).text == "Initializing...");
    CHECK(d.replies.at(0).request.command == Command::ed);
    CHECK(d.replies.at(0).echoed);

    // Unsolicited mode text at connect (some firmware prints it), then the replies.
    const Decoded m = decode_invariant("PR TR ", "independent (default) speed control mode\r\n* 23.142857\r\n* 11.571429\r\n");
    REQUIRE(m.outcomes.size() == 3);
    CHECK(m.events.at(0).kind == EventKind::text);
    CHECK(m.events.at(0).text == "independent (default) speed control mode");
    CHECK(m.replies.at(0).resolution_arcsec_per_position == 23.142857);
    CHECK(m.replies.at(1).resolution_arcsec_per_position == 11.571429);

    // A line beginning with the expected command's letters is text, not an echo.
    const Decoded p = decode_invariant("PP ", "PAN-TILT\r\nPP * 5\r\n");
    REQUIRE(p.outcomes.size() == 2);
    CHECK(p.events.at(0).kind == EventKind::banner);
    CHECK(p.events.at(0).text == "PAN-TILT");
    CHECK(p.replies.at(0).echoed);
    CHECK(p.replies.at(0).position_counts == 5);

    // Decorated lines starting with * or ! are text, not replies.
    const Decoded s = decode_invariant("A ", "*** FLIR ***\r\n!!\r\n*\r\n");
    REQUIRE(s.outcomes.size() == 3);
    CHECK(s.events.at(0).text == "*** FLIR ***");
    CHECK(s.events.at(1).text == "!!");
    CHECK(s.replies.at(0).request.command == Command::a);
}

TEST_CASE("unsolicited replies and expectation bookkeeping", "[ptu][decoder]") {
    Decoder dec;
    const Decoded d = decode("", "*\r\n* 12\r\n! Illegal Command Entered\r\n", 0, &dec);
    REQUIRE(d.replies.size() == 3);
    for (const auto& r : d.replies) {
        CHECK_FALSE(r.solicited);
        CHECK(r.request.command == Command::unknown);
    }
    CHECK(d.replies[1].text == "12");
    CHECK(d.replies[2].error.error == DeviceError::illegal_command);

    dec.expect("PP TP");  // TP has no delimiter yet: the unit has not seen it
    CHECK(dec.expected_count() == 1);
    dec.expect(" ");
    CHECK(dec.expected_count() == 1);  // the lone delimiter adds no command
    dec.clear_expected();
    CHECK(dec.expected_count() == 0);

    // clear_expected() in the middle of an echo: the bytes seen become text.
    dec.expect("PP ");
    Decoded e;
    dec.feed_all("PP", e);
    dec.clear_expected();
    dec.feed_all(" * 3\r\n", e);
    REQUIRE(e.outcomes.size() == 1);
    CHECK(e.events.at(0).text == "PP * 3");

    // reset() drops a partial reply and the expectations.
    dec.expect("PP ");
    Decoded f;
    dec.feed_all("* Current Pan pos", f);
    dec.reset();
    CHECK(dec.expected_count() == 0);
    dec.feed_all("*\r\n", f);
    REQUIRE(f.replies.size() == 1);
    CHECK_FALSE(f.replies[0].solicited);
}

TEST_CASE("bad values and mismatched replies are typed errors", "[ptu][decoder]") {
    {
        const Decoded d = decode_invariant("PP TP ", "* Current Pan position is abc\r\n* 9\r\n");
        REQUIRE(d.outcomes.size() == 2);
        CHECK(d.errors.at(0).kind == DecodeErrorKind::bad_value);
        CHECK(d.errors.at(0).request.command == Command::pp);
        CHECK(d.errors.at(0).text == "Current Pan position is abc");
        CHECK(d.replies.at(0).request.command == Command::tp);
        CHECK(d.replies.at(0).position_counts == 9);
    }
    {
        // A lost PP reply: TP's answer arrives while PP is expected.
        const Decoded d = decode_invariant("PP ", "* Current Tilt position is 5\r\n");
        REQUIRE(d.errors.size() == 1);
        CHECK(d.errors[0].kind == DecodeErrorKind::mismatched_reply);
        CHECK(d.errors[0].request.command == Command::pp);
    }
    for (const auto& [sent, text] : std::vector<std::pair<std::string, std::string>>{
             {"PR ", "* 0 seconds arc per position"}, {"PR ", "* fast"}, {"E ", "* Echoing"}, {"F ", "* ASCII mode"},
             {"L ", "* Limit bounds are"}, {"C ", "* Unknown mode"}, {"PC ", "* maybe"}, {"WP ", "* Pan in X mode"},
             {"O ", "* 13.2,99,97"}, {"O ", "* no volts here"}, {"PS ", "* 99999999999999999999"}}) {
        CAPTURE(sent, text);
        const Decoded d = decode_invariant(sent, text + "\r\n");
        REQUIRE(d.errors.size() == 1);
        CHECK(d.errors[0].kind == DecodeErrorKind::bad_value);
    }
}

TEST_CASE("garbage is reported and the next reply decodes", "[ptu][decoder]") {
    {
        const Decoded d = decode_invariant("PP ", std::string("\x01\x02\xff\x00", 4) + "* 12\r\n");
        REQUIRE(d.outcomes.size() == 2);
        CHECK(d.errors.at(0).kind == DecodeErrorKind::garbage);
        CHECK(d.errors.at(0).discarded_bytes == 4);
        CHECK(d.replies.at(0).position_counts == 12);
    }
    {
        const Decoded d = decode_invariant("A ", "ab\x01" "cd\r\n*\r\n");
        REQUIRE(d.outcomes.size() == 2);
        CHECK(d.errors.at(0).kind == DecodeErrorKind::garbage);
        CHECK(d.errors.at(0).discarded_bytes == 5);
        CHECK(d.replies.at(0).kind == ReplyKind::ok);
    }
    {
        const std::string junk(300, 'x');
        const Decoded d = decode_invariant("PP ", junk + "\r\n* 1\r\n");
        REQUIRE(d.outcomes.size() == 2);
        CHECK(d.errors.at(0).kind == DecodeErrorKind::oversize_line);
        CHECK(d.errors.at(0).discarded_bytes == 300);
        CHECK(d.errors.at(0).text == std::string(Decoder::kDetailBytes, 'x'));
        CHECK(d.errors.at(0).request.command == Command::unknown);
        CHECK(d.replies.at(0).position_counts == 1);
    }
    {
        // An oversize reply line uses up its command's expectation.
        const Decoded d = decode_invariant("PP TP ", "* " + std::string(400, '7') + "\r\n* 2\r\n");
        REQUIRE(d.outcomes.size() == 2);
        CHECK(d.errors.at(0).kind == DecodeErrorKind::oversize_line);
        CHECK(d.errors.at(0).request.command == Command::pp);
        CHECK(d.replies.at(0).request.command == Command::tp);
        CHECK(d.replies.at(0).position_counts == 2);
    }
}

TEST_CASE("endless garbage stays bounded and keeps the error count moving", "[ptu][decoder]") {
    for (const char fill : {'\x07', 'x'}) {
        CAPTURE(static_cast<int>(fill));
        Decoder dec;
        dec.expect("PP ");
        Decoded d;
        const std::string chunk(4096, fill);
        for (int i = 0; i < 256; ++i) dec.feed_all(chunk, d);  // 1 MiB without a line end
        CHECK(d.errors.size() == 256);
        for (const auto& e : d.errors) CHECK(e.discarded_bytes == Decoder::kMaxDiscardBytes);
        CHECK(d.replies.empty());
        CHECK(dec.expected_count() == 1);
        dec.feed_all("\r\n* 3\r\n", d);
        REQUIRE(d.replies.size() == 1);
        CHECK(d.replies[0].position_counts == 3);
    }
}

TEST_CASE("random garbage never crashes and a clean reply follows", "[ptu][decoder]") {
    std::mt19937 rng(7);
    std::uniform_int_distribution<int> byte(0, 255);
    for (int round = 0; round < 50; ++round) {
        std::string junk(2000, '\0');
        for (auto& c : junk) c = static_cast<char>(byte(rng));
        Decoder dec;
        Decoded d;
        dec.feed_all(junk, d);
        dec.reset();
        dec.expect("PR ");
        Decoded after;
        dec.feed_all("\r\n* 23.142857 seconds arc per position\r\n", after);
        REQUIRE(after.replies.size() == 1);
        CHECK(after.replies[0].resolution_arcsec_per_position == 23.142857);
    }
}

TEST_CASE("chunking invariance on a long mixed session", "[ptu][decoder]") {
    const std::string sent =
        "ED\rFT\rPR\rTR\rPN\rPX\rTN\rTX\rPP14000\rTP-13999\rA\rPP\rR\rPS99999\rV\rO\rL\rC\r";
    std::string stream =
        "PAN-TILT CONTROLLER\r\nInitializing...\r\n"
        "ED\r\n*\r\n"
        "\n*\r\n"
        "\n* 23.142857\r\n"
        "\n* 11.571429\r\n"
        "\n* -27067\r\n"
        "\n* 27067\r\n"
        "\n* -27999\r\n"
        "\n* 9333\r\n"
        "\n*\r\n"
        "\n*\r\n"
        "!P\r\n"
        "\n*\r\n"
        "\n* 14000\r\n"
        "\n!T!T!P!P*\r\n"
        "\n! Pan speed cannot exceed 12000 positions/sec\r\n"
        "\n* Pan-Tilt Controller v3.5.2, (C)2010-2022 Teledyne FLIR\r\n"
        "\n* 13.2,99,97,104\r\n"
        "\n* Limit bounds are ENABLED (soft limits enabled)\r\n"
        "\n* Independent speed control mode\r\n";
    stream += std::string("\x05\x06", 2);
    stream += "!T\r\n";
    const Decoded d = decode_invariant(sent, stream);
    REQUIRE(d.replies.size() == 18);
    CHECK(d.events.size() == 4);
    CHECK(d.errors.size() == 1);
    CHECK(d.replies[2].resolution_arcsec_per_position == 23.142857);
    CHECK(d.replies[4].position_counts == -27067);
    CHECK(d.replies[11].position_counts == 14000);
    CHECK(d.replies[12].limit_hits.size() == 4);
    CHECK(d.replies[13].error.error == DeviceError::max_speed);
    CHECK(d.replies[13].error.bound == 12000);
    CHECK(d.replies[13].request.text == "PS99999");
    CHECK(d.replies[16].limit_mode == LimitMode::factory);
    CHECK(d.replies[17].control_mode == ControlMode::independent);
    for (const auto& r : d.replies) CHECK(r.solicited);
    // Every chunk size from 1 to 40 agrees with the whole buffer.
    for (std::size_t n = 1; n <= 40; ++n) {
        CAPTURE(n);
        CHECK(decode(sent, stream, n).outcomes == d.outcomes);
    }
}

TEST_CASE("a late reply matched to the marker behind it is read again as its own command's", "[ptu][decoder]") {
    // The host gave up on PP and sent V to find where the replies stand: PP's late answer
    // arrives first and is matched to V; read again as PP's it gives the count.
    Decoder dec;
    dec.expect("V ");
    REQUIRE(dec.feed("* Current Pan position is -2500\r\n").outcome == Decoder::Outcome::reply);
    CHECK(dec.reply().request.command == Command::v);
    CHECK(dec.expected_count() == 0);
    REQUIRE(dec.retype_last_reply("PP ") == Decoder::Outcome::reply);
    CHECK(dec.reply().request.command == Command::pp);
    CHECK(dec.reply().solicited);
    CHECK(dec.reply().position_counts == -2500);
    CHECK(dec.expected_count() == 0);

    SECTION("an error outcome keeps the reply's text: PR's answer taken for V's marker PR") {
        Decoder d2;
        d2.expect("PR ");
        REQUIRE(d2.feed("* Pan-Tilt Controller v3.5.2, (C)2010-2022 Teledyne FLIR\r\n").outcome == Decoder::Outcome::error);
        REQUIRE(d2.retype_last_reply("V ") == Decoder::Outcome::reply);
        CHECK(d2.reply().request.command == Command::v);
        CHECK(d2.reply().text == "Pan-Tilt Controller v3.5.2, (C)2010-2022 Teledyne FLIR");
    }
    SECTION("read as a query it cannot answer, it is that query's bad value; expectations behind are kept") {
        dec.expect("TP ");
        REQUIRE(dec.retype_last_reply("PR ") == Decoder::Outcome::error);
        CHECK(dec.error().kind == DecodeErrorKind::bad_value);
        CHECK(dec.error().request.command == Command::pr);
        CHECK(dec.expected_count() == 1);
        REQUIRE(dec.feed("* 7\r\n").outcome == Decoder::Outcome::reply);
        CHECK(dec.reply().request.command == Command::tp);
    }
    SECTION("a late '*' read as ED's teaches the echo mode") {
        Decoder d3;
        d3.expect("V ");
        REQUIRE(d3.feed("*\r\n").outcome == Decoder::Outcome::reply);
        REQUIRE(d3.retype_last_reply("ED ") == Decoder::Outcome::reply);
        CHECK(d3.echo_mode() == EchoMode::off);
    }
    SECTION("no delimited command: nothing is read") {
        CHECK(dec.retype_last_reply("PP") == Decoder::Outcome::need_more);
        CHECK(dec.expected_count() == 0);
    }
}
