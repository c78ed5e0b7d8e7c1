// PTU-D48E ASCII requests: the command set, request encoders with parameter validation, and
// parsing of a request token back into its fields (used by the decoder to know what a reply
// answers, and by a device-side implementation to read what the host sent).
// Reference: shared/reference/ptu-d48e.md §2.1, §3, §4.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <variant>

namespace r2d::ptu {

/// The two axes.
enum class Axis : std::uint8_t { pan, tilt };

/// Every command this codec knows, named after its wire mnemonic, plus `unknown` for anything
/// else (E-series extras such as CEC or PHL are sent with encode_raw() and parse as unknown).
enum class Command : std::uint8_t {
    pp, tp,      ///< absolute position target; query: current position
    po, to,      ///< offset from the current position; query: target position
    ps, ts,      ///< desired speed (signed in CV mode); query: desired speed
    pd, td,      ///< speed delta; query: current (instantaneous) speed
    pa, ta,      ///< acceleration
    pb, tb,      ///< base (start-up) speed
    pu, tu,      ///< upper speed bound
    pl, tl,      ///< lower speed bound
    pn, px,      ///< query: pan min / max position in force
    tn, tx,      ///< query: tilt min / max position in force
    pnu, pxu,    ///< user pan min / max position; query and set
    tnu, txu,    ///< user tilt min / max position; query and set
    pr, tr,      ///< query: resolution in arc-seconds per position
    a,           ///< await completion of position commands
    h, hp, ht,   ///< halt both / pan / tilt
    i, s,        ///< immediate / slaved execution
    r, rp, rt, rs,  ///< reset: both axes / pan / tilt / both at once
    l, le, ld, lu,  ///< limits: query / factory limits on / limits off / user limits on
    c, ci, cv,   ///< control mode: query / independent / pure velocity
    pc, pce, pcd,   ///< continuous pan: query / enable / disable
    e, ee, ed,   ///< echo: query / on / off
    f, ft, fv,   ///< feedback: query / terse / verbose
    v,           ///< firmware version
    o,           ///< supply voltage and temperatures
    wp, wt,      ///< query: pan / tilt step mode
    wpf, wph, wpq, wpe, wpa,  ///< pan step mode: full, 1/2, 1/4, 1/8, auto
    wtf, wth, wtq, wte, wta,  ///< tilt step mode: full, 1/2, 1/4, 1/8, auto
    unknown,
};

/// The wire mnemonic in upper case ("PP", "PNU", "WPA"); empty for Command::unknown.
[[nodiscard]] std::string_view symbol(Command c) noexcept;
/// The axis a command belongs to; nullopt for axis-less commands (A, H, R, RS, L, E, ...).
[[nodiscard]] std::optional<Axis> axis_of(Command c) noexcept;
/// R, RP, RT, RS: a reset, whose reply may carry !P/!T pieces.
[[nodiscard]] bool is_reset(Command c) noexcept;
/// The resets that move the tilt: R, RT, RS.
[[nodiscard]] bool resets_tilt(Command c) noexcept;
/// True when the command has a form with a signed integer argument (PP<p>, PS<s>, PNU<p>...).
[[nodiscard]] bool takes_argument(Command c) noexcept;
/// True when the command without argument is a query answered `* <value>` (PP, PO, PR, L, E,
/// V, WP...). Action commands (A, H, LE, EE, ...) answer a bare `*`.
[[nodiscard]] bool is_query_form(Command c) noexcept;

/// Command delimiter. Space is what most clients use; after a CR the unit starts its reply with
/// an LF (§2.2); LF works too (§2.1).
enum class Delimiter : std::uint8_t { space, cr, lf };

/// Step modes of WPx/WTx.
enum class StepMode : std::uint8_t { full, half, quarter, eighth, automatic };
/// LE / LD / LU.
enum class LimitMode : std::uint8_t { factory, disabled, user };
/// CI / CV.
enum class ControlMode : std::uint8_t { independent, velocity };
/// FT / FV.
enum class Feedback : std::uint8_t { terse, verbose };
/// R (both axes, one after the other) / RP / RT / RS (both at once).
enum class ResetTarget : std::uint8_t { both, pan, tilt, both_at_once };

/// Why a request could not be encoded.
enum class EncodeError : std::uint8_t {
    negative_speed,              ///< PS/TS (independent mode), PB/TB, PU/TU, PL/TL below 0
    non_positive_acceleration,   ///< PA/TA below 1
    argument_not_accepted,       ///< encode(c, value) for a command without an argument form
    bad_enum,                    ///< an Axis/StepMode/... value outside its enumerators
    bad_mnemonic,                ///< encode_raw(): empty, longer than 8, or not letters only
    unknown_command,             ///< encode(Command::unknown)
};
[[nodiscard]] std::string_view to_string(EncodeError e) noexcept;

/// Result of an encoder: the request bytes including the delimiter, or why not.
using Encoded = std::variant<std::string, EncodeError>;

/// Parameterless form: a query (PP, L, V...) or an action (A, H, LE, PCE, WPA...).
[[nodiscard]] Encoded encode(Command c, Delimiter d = Delimiter::space);
/// Set form `<mnemonic><argument>` with the checks listed in EncodeError. PS/TS accept a
/// negative speed here (pure velocity mode); encode_speed() is the independent-mode form.
[[nodiscard]] Encoded encode(Command c, std::int32_t argument, Delimiter d = Delimiter::space);

// Typed encoders. Positions are in counts, speeds in positions/s, accelerations in positions/s².
[[nodiscard]] Encoded encode_position(Axis axis, std::int32_t position_counts, Delimiter d = Delimiter::space);
[[nodiscard]] Encoded query_position(Axis axis, Delimiter d = Delimiter::space);
[[nodiscard]] Encoded encode_offset(Axis axis, std::int32_t offset_counts, Delimiter d = Delimiter::space);
[[nodiscard]] Encoded query_target_position(Axis axis, Delimiter d = Delimiter::space);
/// Independent mode: an unsigned magnitude (negative is refused).
[[nodiscard]] Encoded encode_speed(Axis axis, std::int32_t speed_pos_per_s, Delimiter d = Delimiter::space);
/// Pure velocity mode (CV): a signed velocity.
[[nodiscard]] Encoded encode_velocity(Axis axis, std::int32_t velocity_pos_per_s, Delimiter d = Delimiter::space);
[[nodiscard]] Encoded query_speed(Axis axis, Delimiter d = Delimiter::space);
[[nodiscard]] Encoded encode_speed_delta(Axis axis, std::int32_t delta_pos_per_s, Delimiter d = Delimiter::space);
/// PD/TD: the current, instantaneous speed.
[[nodiscard]] Encoded query_current_speed(Axis axis, Delimiter d = Delimiter::space);
[[nodiscard]] Encoded encode_acceleration(Axis axis, std::int32_t acceleration_pos_per_s2, Delimiter d = Delimiter::space);
[[nodiscard]] Encoded query_acceleration(Axis axis, Delimiter d = Delimiter::space);
[[nodiscard]] Encoded encode_base_speed(Axis axis, std::int32_t speed_pos_per_s, Delimiter d = Delimiter::space);
[[nodiscard]] Encoded query_base_speed(Axis axis, Delimiter d = Delimiter::space);
[[nodiscard]] Encoded encode_upper_speed(Axis axis, std::int32_t speed_pos_per_s, Delimiter d = Delimiter::space);
[[nodiscard]] Encoded query_upper_speed(Axis axis, Delimiter d = Delimiter::space);
[[nodiscard]] Encoded encode_lower_speed(Axis axis, std::int32_t speed_pos_per_s, Delimiter d = Delimiter::space);
[[nodiscard]] Encoded query_lower_speed(Axis axis, Delimiter d = Delimiter::space);
/// PN/TN and PX/TX: the limits in force.
[[nodiscard]] Encoded query_min_position(Axis axis, Delimiter d = Delimiter::space);
[[nodiscard]] Encoded query_max_position(Axis axis, Delimiter d = Delimiter::space);
/// PNU/TNU and PXU/TXU: user limits, enforced after LU.
[[nodiscard]] Encoded encode_user_min_position(Axis axis, std::int32_t position_counts, Delimiter d = Delimiter::space);
[[nodiscard]] Encoded encode_user_max_position(Axis axis, std::int32_t position_counts, Delimiter d = Delimiter::space);
[[nodiscard]] Encoded query_user_min_position(Axis axis, Delimiter d = Delimiter::space);
[[nodiscard]] Encoded query_user_max_position(Axis axis, Delimiter d = Delimiter::space);
[[nodiscard]] Encoded query_resolution(Axis axis, Delimiter d = Delimiter::space);
[[nodiscard]] Encoded encode_await(Delimiter d = Delimiter::space);
/// H with no axis, HP/HT with one.
[[nodiscard]] Encoded encode_halt(std::optional<Axis> axis = std::nullopt, Delimiter d = Delimiter::space);
[[nodiscard]] Encoded encode_immediate_mode(Delimiter d = Delimiter::space);
[[nodiscard]] Encoded encode_slaved_mode(Delimiter d = Delimiter::space);
[[nodiscard]] Encoded encode_reset(ResetTarget target, Delimiter d = Delimiter::space);
[[nodiscard]] Encoded encode_limit_mode(LimitMode mode, Delimiter d = Delimiter::space);
[[nodiscard]] Encoded query_limit_mode(Delimiter d = Delimiter::space);
[[nodiscard]] Encoded encode_control_mode(ControlMode mode, Delimiter d = Delimiter::space);
[[nodiscard]] Encoded query_control_mode(Delimiter d = Delimiter::space);
[[nodiscard]] Encoded encode_continuous_pan(bool enabled, Delimiter d = Delimiter::space);
[[nodiscard]] Encoded query_continuous_pan(Delimiter d = Delimiter::space);
[[nodiscard]] Encoded encode_echo(bool on, Delimiter d = Delimiter::space);
[[nodiscard]] Encoded query_echo(Delimiter d = Delimiter::space);
[[nodiscard]] Encoded encode_feedback(Feedback mode, Delimiter d = Delimiter::space);
[[nodiscard]] Encoded query_feedback(Delimiter d = Delimiter::space);
[[nodiscard]] Encoded query_version(Delimiter d = Delimiter::space);
[[nodiscard]] Encoded query_unit_status(Delimiter d = Delimiter::space);
[[nodiscard]] Encoded encode_step_mode(Axis axis, StepMode mode, Delimiter d = Delimiter::space);
[[nodiscard]] Encoded query_step_mode(Axis axis, Delimiter d = Delimiter::space);
/// Any other mnemonic (CEC, PHL, RD, NI...), letters only, 1..8 of them, sent in upper case,
/// optionally with a signed argument (RPS4000).
[[nodiscard]] Encoded encode_raw(std::string_view mnemonic, std::optional<std::int32_t> argument = std::nullopt,
                                 Delimiter d = Delimiter::space);

/// The command for an axis-generic operation: command_for(Command::pp, Axis::tilt) == tp.
/// Returns `c` unchanged when it has no axis counterpart.
[[nodiscard]] Command command_for(Command pan_form, Axis axis) noexcept;

/// A request token split into its fields.
struct Request {
    Command command = Command::unknown;
    /// The signed decimal argument (PP-2500 -> -2500) when present and numeric.
    std::optional<std::int64_t> argument;
    /// The token as sent, without delimiter (kept for messages: "PP4000 refused: ...").
    std::string text;

    /// A query: no argument and the command has a query form.
    [[nodiscard]] bool is_query() const noexcept { return !argument && is_query_form(command); }
};

/// Parses one token (no delimiter): case-insensitive, longest mnemonic first; the rest must be
/// empty or, for commands with an argument form, an optionally signed decimal integer that
/// fits in 32 bits. Anything else is Command::unknown (e.g. "VV", "PPX", "CEC", "PP99999999999").
[[nodiscard]] Request parse_request(std::string_view token);

}  // namespace r2d::ptu
