// PTU-D48E request encoders (exact bytes, every delimiter, parameter validation) and request
// parsing.
#include "ptu_test_util.hpp"

#include <catch2/catch.hpp>

using namespace r2d::ptu;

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

TEST_CASE("every encoder's exact bytes", "[ptu][commands]") {
    const auto P = Axis::pan;
    const auto T = Axis::tilt;
    const std::pair<Encoded, const char*> rows[] = {
        {encode_position(P, -2500), "PP-2500 "},       {encode_position(T, -13999), "TP-13999 "},
        {encode_position(P, 14000), "PP14000 "},       {encode_position(P, 0), "PP0 "},
        {query_position(P), "PP "},                    {query_position(T), "TP "},
        {encode_offset(P, 1500), "PO1500 "},           {encode_offset(T, -100), "TO-100 "},
        {query_target_position(P), "PO "},             {query_target_position(T), "TO "},
        {encode_speed(P, 1900), "PS1900 "},            {encode_speed(T, 0), "TS0 "},
        {encode_velocity(P, -4000), "PS-4000 "},       {encode_velocity(T, 250), "TS250 "},
        {query_speed(P), "PS "},                       {query_speed(T), "TS "},
        {encode_speed_delta(P, -50), "PD-50 "},        {encode_speed_delta(T, 75), "TD75 "},
        {query_current_speed(P), "PD "},               {query_current_speed(T), "TD "},
        {encode_acceleration(P, 3000), "PA3000 "},     {encode_acceleration(T, 2000), "TA2000 "},
        {query_acceleration(P), "PA "},                {query_acceleration(T), "TA "},
        {encode_base_speed(P, 1000), "PB1000 "},       {encode_base_speed(T, 0), "TB0 "},
        {query_base_speed(P), "PB "},                  {query_base_speed(T), "TB "},
        {encode_upper_speed(P, 4000), "PU4000 "},      {encode_upper_speed(T, 12000), "TU12000 "},
        {query_upper_speed(P), "PU "},                 {query_upper_speed(T), "TU "},
        {encode_lower_speed(P, 31), "PL31 "},          {encode_lower_speed(T, 0), "TL0 "},
        {query_lower_speed(P), "PL "},                 {query_lower_speed(T), "TL "},
        {query_min_position(P), "PN "},                {query_max_position(P), "PX "},
        {query_min_position(T), "TN "},                {query_max_position(T), "TX "},
        {encode_user_min_position(P, -27067), "PNU-27067 "}, {encode_user_max_position(P, 27067), "PXU27067 "},
        {encode_user_min_position(T, -27999), "TNU-27999 "}, {encode_user_max_position(T, 9333), "TXU9333 "},
        {query_user_min_position(P), "PNU "},          {query_user_max_position(P), "PXU "},
        {query_user_min_position(T), "TNU "},          {query_user_max_position(T), "TXU "},
        {query_resolution(P), "PR "},                  {query_resolution(T), "TR "},
        {encode_await(), "A "},
        {encode_halt(), "H "},                         {encode_halt(P), "HP "},
        {encode_halt(T), "HT "},
        {encode_immediate_mode(), "I "},               {encode_slaved_mode(), "S "},
        {encode_reset(ResetTarget::both), "R "},       {encode_reset(ResetTarget::pan), "RP "},
        {encode_reset(ResetTarget::tilt), "RT "},      {encode_reset(ResetTarget::both_at_once), "RS "},
        {query_limit_mode(), "L "},                    {encode_limit_mode(LimitMode::factory), "LE "},
        {encode_limit_mode(LimitMode::disabled), "LD "}, {encode_limit_mode(LimitMode::user), "LU "},
        {query_control_mode(), "C "},                  {encode_control_mode(ControlMode::independent), "CI "},
        {encode_control_mode(ControlMode::velocity), "CV "},
        {query_continuous_pan(), "PC "},               {encode_continuous_pan(true), "PCE "},
        {encode_continuous_pan(false), "PCD "},
        {query_echo(), "E "},                          {encode_echo(true), "EE "},
        {encode_echo(false), "ED "},
        {query_feedback(), "F "},                      {encode_feedback(Feedback::terse), "FT "},
        {encode_feedback(Feedback::verbose), "FV "},
        {query_version(), "V "},                       {query_unit_status(), "O "},
        {query_step_mode(P), "WP "},                   {query_step_mode(T), "WT "},
        {encode_step_mode(P, StepMode::full), "WPF "}, {encode_step_mode(P, StepMode::half), "WPH "},
        {encode_step_mode(P, StepMode::quarter), "WPQ "}, {encode_step_mode(P, StepMode::eighth), "WPE "},
        {encode_step_mode(P, StepMode::automatic), "WPA "},
        {encode_step_mode(T, StepMode::full), "WTF "}, {encode_step_mode(T, StepMode::half), "WTH "},
        {encode_step_mode(T, StepMode::quarter), "WTQ "}, {encode_step_mode(T, StepMode::eighth), "WTE "},
        {encode_step_mode(T, StepMode::automatic), "WTA "},
        {encode_raw("cec"), "CEC "},                   {encode_raw("PHL"), "PHL "},
        {encode_raw("RPS", 4000), "RPS4000 "},         {encode_raw("rd"), "RD "},
        {encode(Command::ps, -1000), "PS-1000 "},      {encode(Command::txu, 9333), "TXU9333 "},
        {encode(Command::pp, 2147483647), "PP2147483647 "},
        {encode(Command::pp, -2147483647 - 1), "PP-2147483648 "},
    };
    for (const auto& [encoded, bytes] : rows) {
        CAPTURE(bytes);
        CHECK(ok(encoded) == bytes);
    }
}

TEST_CASE("delimiters: space, CR and LF", "[ptu][commands]") {
    CHECK(ok(encode_position(Axis::pan, 14000, Delimiter::space)) == "PP14000 ");
    CHECK(ok(encode_position(Axis::pan, 14000, Delimiter::cr)) == "PP14000\r");
    CHECK(ok(encode_position(Axis::pan, 14000, Delimiter::lf)) == "PP14000\n");
    CHECK(ok(encode(Command::ed, Delimiter::cr)) == "ED\r");
    CHECK(ok(query_resolution(Axis::tilt, Delimiter::lf)) == "TR\n");
    CHECK(ok(encode_raw("CEC", std::nullopt, Delimiter::cr)) == "CEC\r");
    CHECK(err(encode(Command::a, static_cast<Delimiter>(9))) == EncodeError::bad_enum);
}

TEST_CASE("every Command encodes to its symbol and parses back", "[ptu][commands]") {
    for (int i = 0; i < static_cast<int>(Command::unknown); ++i) {
        const auto c = static_cast<Command>(i);
        CAPTURE(symbol(c));
        REQUIRE_FALSE(symbol(c).empty());
        CHECK(ok(encode(c)) == std::string(symbol(c)) + " ");
        const Request r = parse_request(symbol(c));
        CHECK(r.command == c);
        CHECK_FALSE(r.argument.has_value());
        CHECK(r.is_query() == is_query_form(c));
        if (takes_argument(c)) {
            const Request set = parse_request(std::string(symbol(c)) + "-12");
            CHECK(set.command == c);
            CHECK(set.argument == -12);
            CHECK_FALSE(set.is_query());
        }
    }
    CHECK(err(encode(Command::unknown)) == EncodeError::unknown_command);
}

TEST_CASE("parameter validation", "[ptu][commands]") {
    const auto P = Axis::pan;
    const auto T = Axis::tilt;
    CHECK(err(encode_speed(P, -1)) == EncodeError::negative_speed);
    CHECK(err(encode_speed(T, -4000)) == EncodeError::negative_speed);
    CHECK(err(encode_base_speed(P, -1)) == EncodeError::negative_speed);
    CHECK(err(encode_upper_speed(T, -1)) == EncodeError::negative_speed);
    CHECK(err(encode_lower_speed(P, -31)) == EncodeError::negative_speed);
    CHECK(err(encode_acceleration(P, 0)) == EncodeError::non_positive_acceleration);
    CHECK(err(encode_acceleration(T, -2000)) == EncodeError::non_positive_acceleration);
    CHECK(ok(encode_acceleration(P, 1)) == "PA1 ");
    CHECK(err(encode(Command::pa, 0)) == EncodeError::non_positive_acceleration);
    CHECK(err(encode(Command::pu, -5)) == EncodeError::negative_speed);
    for (const Command c : {Command::a, Command::h, Command::pn, Command::px, Command::tn, Command::tx, Command::pr,
                            Command::tr, Command::r, Command::l, Command::le, Command::e, Command::v, Command::o,
                            Command::wp, Command::wpa, Command::pce}) {
        CAPTURE(symbol(c));
        CHECK(err(encode(c, 5)) == EncodeError::argument_not_accepted);
    }
    CHECK(err(encode(Command::unknown, 5)) == EncodeError::unknown_command);
    const auto bad_axis = static_cast<Axis>(7);
    CHECK(err(encode_position(bad_axis, 0)) == EncodeError::bad_enum);
    CHECK(err(query_resolution(bad_axis)) == EncodeError::bad_enum);
    CHECK(err(encode_halt(bad_axis)) == EncodeError::bad_enum);
    CHECK(err(encode_step_mode(P, static_cast<StepMode>(9))) == EncodeError::bad_enum);
    CHECK(err(encode_step_mode(bad_axis, StepMode::full)) == EncodeError::bad_enum);
    CHECK(err(encode_reset(static_cast<ResetTarget>(9))) == EncodeError::bad_enum);
    CHECK(err(encode_limit_mode(static_cast<LimitMode>(9))) == EncodeError::bad_enum);
    CHECK(err(encode_control_mode(static_cast<ControlMode>(9))) == EncodeError::bad_enum);
    CHECK(err(encode_feedback(static_cast<Feedback>(9))) == EncodeError::bad_enum);
    CHECK(err(encode_raw("")) == EncodeError::bad_mnemonic);
    CHECK(err(encode_raw("C3C")) == EncodeError::bad_mnemonic);
    CHECK(err(encode_raw("PP 1")) == EncodeError::bad_mnemonic);
    CHECK(err(encode_raw("ABCDEFGHI")) == EncodeError::bad_mnemonic);
    CHECK(ok(encode_raw("ABCDEFGH")) == "ABCDEFGH ");
    CHECK_FALSE(to_string(EncodeError::negative_speed).empty());
}

TEST_CASE("parse_request", "[ptu][commands]") {
    struct Row {
        const char* token;
        Command command;
        std::optional<std::int64_t> argument;
    };
    const Row rows[] = {
        {"PP-2500", Command::pp, -2500},   {"pp", Command::pp, std::nullopt}, {"pp4000", Command::pp, 4000},
        {"Tp-1900", Command::tp, -1900},   {"PS+100", Command::ps, 100},      {"PCE", Command::pce, std::nullopt},
        {"pc", Command::pc, std::nullopt}, {"PNU-27067", Command::pnu, -27067}, {"txu9333", Command::txu, 9333},
        {"PN", Command::pn, std::nullopt}, {"WPA", Command::wpa, std::nullopt}, {"wt", Command::wt, std::nullopt},
        {"LU", Command::lu, std::nullopt}, {"RS", Command::rs, std::nullopt}, {"R", Command::r, std::nullopt},
        {"RT", Command::rt, std::nullopt}, {"a", Command::a, std::nullopt},   {"HP", Command::hp, std::nullopt},
        {"PP2147483647", Command::pp, 2147483647},
        // Not commands of this codec, or malformed:
        {"VV", Command::unknown, std::nullopt},  {"CEC", Command::unknown, std::nullopt},
        {"PPX", Command::unknown, std::nullopt}, {"PP99999999999", Command::unknown, std::nullopt},
        {"PP2147483648", Command::unknown, std::nullopt}, {"A5", Command::unknown, std::nullopt},
        {"PN5", Command::unknown, std::nullopt}, {"PP-", Command::unknown, std::nullopt},
        {"RPS4000", Command::unknown, std::nullopt}, {"", Command::unknown, std::nullopt},
        {"POS", Command::unknown, std::nullopt},
    };
    for (const auto& row : rows) {
        CAPTURE(row.token);
        const Request r = parse_request(row.token);
        CHECK(r.command == row.command);
        CHECK(r.argument == row.argument);
        CHECK(r.text == row.token);
    }
    CHECK(axis_of(Command::tp) == Axis::tilt);
    CHECK(axis_of(Command::pnu) == Axis::pan);
    CHECK_FALSE(axis_of(Command::rs).has_value());
    CHECK(command_for(Command::pxu, Axis::tilt) == Command::txu);
    CHECK(command_for(Command::pxu, Axis::pan) == Command::pxu);
}
