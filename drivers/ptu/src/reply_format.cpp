#include "r2d/ptu/reply_format.hpp"

#include <cstdio>

namespace r2d::ptu::reply {

namespace {

std::string worded(std::string_view before, Axis axis, std::string_view middle, std::int64_t value,
                   std::string_view units, Feedback f) {
    if (f == Feedback::terse) return std::to_string(value);
    std::string s(before);
    s += axis_word(axis);
    s += middle;
    s += std::to_string(value);
    s += units;
    return s;
}

}  // namespace

std::string ok_line() { return "*\r\n"; }
std::string value_line(std::string_view text) { return "* " + std::string(text) + "\r\n"; }
std::string error_line(std::string_view text) { return "! " + std::string(text) + "\r\n"; }

std::string reset_line(ResetTarget target) {
    switch (target) {
        case ResetTarget::tilt: return "!T!T*\r\n";
        case ResetTarget::pan: return "!P!P*\r\n";
        case ResetTarget::both:
        case ResetTarget::both_at_once: break;
    }
    return "!T!T!P!P*\r\n";
}

std::string limit_event_line(Axis axis) { return axis == Axis::pan ? "!P\r\n" : "!T\r\n"; }

std::string_view axis_word(Axis axis) noexcept { return axis == Axis::pan ? "Pan" : "Tilt"; }

std::string position(Axis axis, std::int64_t counts, Feedback f) {
    return worded("Current ", axis, " position is ", counts, "", f);
}
std::string target_position(Axis axis, std::int64_t counts, Feedback f) {
    return worded("Target ", axis, " position is ", counts, "", f);
}
std::string resolution(double arcsec_per_position, Feedback f) {
    char buf[64];
    std::snprintf(buf, sizeof buf, "%.6f", arcsec_per_position);
    if (f == Feedback::terse) return buf;
    return std::string(buf) + " seconds arc per position";
}
std::string desired_speed(Axis axis, std::int64_t v, Feedback f) {
    return worded("Target ", axis, " speed is ", v, " positions/sec", f);
}
std::string current_speed(Axis axis, std::int64_t v, Feedback f) {
    return worded("Current ", axis, " speed is ", v, " positions/sec", f);
}
std::string acceleration(Axis axis, std::int64_t a, Feedback f, std::string_view units) {
    return worded("", axis, " acceleration is ", a, units.empty() ? std::string() : " " + std::string(units), f);
}
std::string base_speed(Axis axis, std::int64_t v, Feedback f) {
    return worded("Current ", axis, " base speed is ", v, " positions/sec", f);
}
std::string upper_speed(Axis axis, std::int64_t v, Feedback f) {
    return worded("Maximum ", axis, " speed is ", v, " positions/sec", f);
}
std::string lower_speed(Axis axis, std::int64_t v, Feedback f) {
    return worded("Minimum ", axis, " speed is ", v, " positions/sec", f);
}
std::string min_position(Axis axis, std::int64_t counts, Feedback f) {
    return worded("Minimum ", axis, " position is ", counts, "", f);
}
std::string max_position(Axis axis, std::int64_t counts, Feedback f) {
    return worded("Maximum ", axis, " position is ", counts, "", f);
}

std::string limit_mode(LimitMode mode) {
    switch (mode) {
        case LimitMode::disabled: return "Limit bounds are DISABLED (hard limits only: use care)";
        case LimitMode::user: return "Limit bounds are USER DEFINED (user limits enabled)";
        case LimitMode::factory: break;
    }
    return "Limit bounds are ENABLED (soft limits enabled)";
}
std::string echo(bool on) { return on ? "Echoing ON" : "Echoing OFF"; }
std::string feedback(Feedback mode) {
    return mode == Feedback::verbose ? "ASCII verbose mode" : "ASCII terse mode";
}
std::string control_mode(ControlMode mode) {
    return mode == ControlMode::independent ? "Independent speed control mode" : "Pure velocity speed control mode";
}
std::string continuous_pan(bool enabled) {
    return enabled ? "Continuous pan rotation is ENABLED" : "Continuous pan rotation is DISABLED";
}
std::string step_mode(Axis axis, StepMode mode) {
    std::string_view word = "Eighth";
    switch (mode) {
        case StepMode::full: word = "Full"; break;
        case StepMode::half: word = "Half"; break;
        case StepMode::quarter: word = "Quarter"; break;
        case StepMode::eighth: word = "Eighth"; break;
        case StepMode::automatic: word = "Auto"; break;
    }
    return std::string(axis_word(axis)) + " in " + std::string(word) + " step mode";
}

std::string max_position_error(Axis axis, std::int64_t bound) {
    return "Maximum allowable " + std::string(axis_word(axis)) + " position is " + std::to_string(bound);
}
std::string min_position_error(Axis axis, std::int64_t bound) {
    return "Minimum allowable " + std::string(axis_word(axis)) + " position is " + std::to_string(bound);
}
std::string max_speed_error(Axis axis, std::int64_t bound) {
    return std::string(axis_word(axis)) + " speed cannot exceed " + std::to_string(bound) + " positions/sec";
}
std::string min_speed_error(std::int64_t bound) {
    return "Motor speed cannot be less than " + std::to_string(bound) + " pos/sec";
}
std::string_view illegal_command() noexcept { return "Illegal Command Entered"; }
std::string_view illegal_argument() noexcept { return "Illegal argument"; }

}  // namespace r2d::ptu::reply
