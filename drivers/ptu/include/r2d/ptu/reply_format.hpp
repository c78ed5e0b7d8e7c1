// Device-side PTU-D48E reply texts (unit -> host), the single place where the exact wording of
// shared/reference/ptu-d48e.md §2.5 (queries) and §2.6 (errors) lives. Used by the simulator;
// the decoder's tests can round-trip them. Every function returns the text after "* " or "! "
// without the line end; line() and friends add the framing.
#pragma once

#include "r2d/ptu/commands.hpp"

#include <cstdint>
#include <string>
#include <string_view>

namespace r2d::ptu::reply {

/// "*\r\n": a set command accepted (no trailing space, §2.2).
[[nodiscard]] std::string ok_line();
/// "* <text>\r\n".
[[nodiscard]] std::string value_line(std::string_view text);
/// "! <text>\r\n".
[[nodiscard]] std::string error_line(std::string_view text);
/// Reset output: "!T!T!P!P*\r\n" (R, RS), "!T!T*\r\n" (RT), "!P!P*\r\n" (RP).
[[nodiscard]] std::string reset_line(ResetTarget target);
/// Asynchronous limit hit: "!P\r\n" or "!T\r\n".
[[nodiscard]] std::string limit_event_line(Axis axis);

/// "Pan" / "Tilt".
[[nodiscard]] std::string_view axis_word(Axis axis) noexcept;

// Numeric queries: the verbose wording, or the bare number in terse mode.
/// PP/TP: "Current Pan position is 2000".
[[nodiscard]] std::string position(Axis axis, std::int64_t counts, Feedback f);
/// PO/TO: "Target Pan position is 2000".
[[nodiscard]] std::string target_position(Axis axis, std::int64_t counts, Feedback f);
/// PR/TR: "23.142857 seconds arc per position" (six decimals).
[[nodiscard]] std::string resolution(double arcsec_per_position, Feedback f);
/// PS/TS: "Target Pan speed is 1000 positions/sec".
[[nodiscard]] std::string desired_speed(Axis axis, std::int64_t pos_per_s, Feedback f);
/// PD/TD: "Current Pan speed is 450 positions/sec".
[[nodiscard]] std::string current_speed(Axis axis, std::int64_t pos_per_s, Feedback f);
/// PA/TA: "Pan acceleration is 2000 positions/sec^2" (units suffix unverified, §2.5: CARMEN's
/// D46 client reads this wording; PTUFree's parser would fail on a digit after the number).
[[nodiscard]] std::string acceleration(Axis axis, std::int64_t pos_per_s2, Feedback f,
                                       std::string_view units = "positions/sec^2");
/// PB/TB: "Current Pan base speed is 1000 positions/sec".
[[nodiscard]] std::string base_speed(Axis axis, std::int64_t pos_per_s, Feedback f);
/// PU/TU: "Maximum Pan speed is 12000 positions/sec".
[[nodiscard]] std::string upper_speed(Axis axis, std::int64_t pos_per_s, Feedback f);
/// PL/TL: "Minimum Pan speed is 0 positions/sec".
[[nodiscard]] std::string lower_speed(Axis axis, std::int64_t pos_per_s, Feedback f);
/// PN/TN and PNU/TNU: "Minimum Pan position is -27067" (the user-limit prefix is unverified;
/// HMORRIS's offsets match this wording).
[[nodiscard]] std::string min_position(Axis axis, std::int64_t counts, Feedback f);
/// PX/TX and PXU/TXU: "Maximum Tilt position is 9333".
[[nodiscard]] std::string max_position(Axis axis, std::int64_t counts, Feedback f);

// Mode queries: their words stay in terse mode (D46-UM: `F * ASCII terse mode`).
/// L: "Limit bounds are ENABLED (soft limits enabled)", "... DISABLED (hard limits only: use
/// care)", "Limit bounds are USER DEFINED (user limits enabled)" (user wording unverified).
[[nodiscard]] std::string limit_mode(LimitMode mode);
/// E: "Echoing ON" / "Echoing OFF".
[[nodiscard]] std::string echo(bool on);
/// F: "ASCII verbose mode" / "ASCII terse mode".
[[nodiscard]] std::string feedback(Feedback mode);
/// C: "Independent speed control mode" / "Pure velocity speed control mode" (CV unverified).
[[nodiscard]] std::string control_mode(ControlMode mode);
/// PC: "Continuous pan rotation is ENABLED" / "... DISABLED" (unverified).
[[nodiscard]] std::string continuous_pan(bool enabled);
/// WP/WT: "Pan in Eighth step mode", "Tilt in Auto step mode" (unverified).
[[nodiscard]] std::string step_mode(Axis axis, StepMode mode);

// Errors (§2.6).
/// "Maximum allowable Pan position is 27067".
[[nodiscard]] std::string max_position_error(Axis axis, std::int64_t bound_counts);
/// "Minimum allowable Tilt position is -27999".
[[nodiscard]] std::string min_position_error(Axis axis, std::int64_t bound_counts);
/// "Pan speed cannot exceed 12000 positions/sec".
[[nodiscard]] std::string max_speed_error(Axis axis, std::int64_t bound_pos_per_s);
/// "Motor speed cannot be less than 31 pos/sec".
[[nodiscard]] std::string min_speed_error(std::int64_t bound_pos_per_s);
/// "Illegal Command Entered".
[[nodiscard]] std::string_view illegal_command() noexcept;
/// "Illegal argument".
[[nodiscard]] std::string_view illegal_argument() noexcept;

}  // namespace r2d::ptu::reply
