// The sweep scheduler of r2dlidard: drives the PTU-D48E through a PtuDriver it does not own, on
// the daemon's io_context. Modes idle (pan halted) and capture (continuous 360° pan or
// step-and-scan; the daemon's calibrate mode uses the capture motion, its calibration controller
// counts the capture pipeline's sweeps). It keeps the tilt at the quantised −α in
// "tilt" correction mode (never touches it in "software" mode), and it is the authority on sweep
// boundaries: it reports sweeps started, completed and interrupted (PTU lost, tilt moving, pan not
// at speed, mode change; unnumbered: the capture pipeline's ids are the sweeps' ids), so that the
// capture pipeline never publishes a sweep that spans a fault
// or a tilt move as whole. It follows the driver's state (the daemon forwards it): while the PTU is
// absent it stays in the requested mode and waits; after a reconnect it re-issues what the driver
// does not re-apply itself (the driver re-applies pan_continuous; tilt and step moves are the
// scheduler's). Command failures go to a callback; it never throws and never stops.
#pragma once

#include "r2d/common/result.hpp"
#include "r2d/daemon/clock.hpp"
#include "r2d/daemon/devices.hpp"
#include "r2d/daemon/online_bias.hpp"
#include "r2d/ptu_d48e/driver.hpp"

#include <boost/asio/io_context.hpp>

#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>

namespace r2d::daemon {

enum class SchedulerMode : std::uint8_t {
    idle,       ///< pan halted (the tilt is still kept in tilt mode)
    capture,    ///< the capture motion, sweep after sweep
};
[[nodiscard]] std::string_view to_string(SchedulerMode m) noexcept;

enum class PanMotion : std::uint8_t {
    continuous,     ///< velocity mode at speed_deg_s, one way round (slip ring)
    step_and_scan,  ///< move to the next step (await), dwell for scans_per_step scans, repeat
};
[[nodiscard]] std::string_view to_string(PanMotion m) noexcept;

struct SchedulerOptions {
    PanMotion motion = PanMotion::continuous;
    /// Pan speed magnitude, °/s: the continuous pan's, and the moves' between steps. 20°/s with
    /// the UTM-30LX's 40 Hz is 0.5° between scans. At most the unit's PU (77°/s at ⅛ step).
    double speed_deg_s = 20.0;
    /// Pan toward decreasing angles (continuous, and the order of the steps).
    bool reverse = false;
    /// Step-and-scan: the pan step (360 / step_deg steps make a sweep, rounded up), the first
    /// step's angle, and the scans to wait for at each step once the pan has arrived.
    double step_deg = 0.5;
    double step_start_deg = 0.0;
    int scans_per_step = 1;
    BiasCorrectionMode correction = BiasCorrectionMode::software;
    /// τ₀ (OnlineBiasOptions::tilt_zero_rad): the tilt command levels α + τ₀.
    double tilt_zero_rad = 0.0;
    /// How often the pan travel of a continuous sweep is read from the driver's pan model.
    std::chrono::milliseconds progress_period{50};
    /// A continuous sweep starts once the pan model's rate is within this fraction of the
    /// commanded speed (one fit's rate scatters by a few per cent on a loaded host)...
    double at_speed_tolerance = 0.15;
    /// ...and has stayed so this long: the pan model's linear fit spans ~12 polls (~0.5 s at
    /// 9600 baud) and lags the angle while the pan still accelerates (1° at 75°/s).
    std::chrono::milliseconds pan_settle{600};
    /// A sweep is interrupted when the rate has been off, or the pan angle unknown, this long.
    std::chrono::milliseconds pan_fault_limit{500};
    /// A failed motion or tilt command is re-issued after this (while the PTU is ready; a
    /// reconnect re-issues at once).
    std::chrono::milliseconds retry_delay{1000};

    friend bool operator==(const SchedulerOptions&, const SchedulerOptions&) = default;
};
/// Checks the options: the first one out of range, in words.
[[nodiscard]] Result<> validate(const SchedulerOptions& options);

/// A sweep boundary of the motion. Each sweep ends completed or interrupted, and a new one starts
/// when the motion is steady again.
struct SweepEvent {
    enum class Kind : std::uint8_t { started, completed, interrupted };
    Kind kind = Kind::started;
    std::int64_t start_host_ns = 0;  ///< CLOCK_MONOTONIC ns (transport::monotonic_now_ns)
    std::int64_t host_ns = 0;        ///< this event's instant (completed: the 360° crossing)
    double start_pan_rad = 0.0;      ///< pan at the start (continuous: the model's; step: the step)
    double travel_rad = 0.0;         ///< signed pan travel at this event (2π·sign when completed)
    double tilt_rad = 0.0;           ///< the commanded tilt during the sweep
    std::string reason;              ///< interrupted: why
};
[[nodiscard]] std::string_view to_string(SweepEvent::Kind k) noexcept;

/// Callbacks, all on the io thread; they must not throw (exceptions are caught and logged).
struct SchedulerCallbacks {
    std::function<void(const SweepEvent&)> on_sweep;
    /// `moving` true: "tilt moving", the capture pipeline must interrupt and restart its sweep;
    /// false: the tilt has reached `tilt_rad` (the new tilt_now().commanded_rad).
    std::function<void(bool moving, double tilt_rad)> on_tilt;
    /// A command failed (CommandResult::describe(), prefixed with what it was for), or an axis
    /// hit a limit and is being recovered.
    std::function<void(const std::string& what)> on_failure;
    /// A limit recovery finished: the axis is reset and the mode's motion resumed.
    std::function<void(const std::string& what)> on_recovered;
};

/// A snapshot for STATUS, readable from any thread.
struct SchedulerStatus {
    SchedulerMode mode = SchedulerMode::idle;
    PanMotion motion = PanMotion::continuous;
    BiasCorrectionMode correction = BiasCorrectionMode::software;
    ptu_d48e::State ptu_state = ptu_d48e::State::absent;
    bool motion_steady = false;      ///< the motion is commanded and acknowledged on this connection
    bool tilt_moving = false;
    bool tilt_known = false;         ///< commanded_tilt_rad is a position the unit reached/reported
    double commanded_tilt_rad = 0.0;
    std::optional<std::int64_t> tilt_target_counts;  ///< tilt mode: the position being kept
    double alpha_rad = 0.0;          ///< the α last given to apply_alpha
    bool sweep_active = false;
    double sweep_travel_deg = 0.0;
    std::uint64_t sweeps_completed = 0, sweeps_interrupted = 0;
    std::int64_t step_index = 0;     ///< step-and-scan: the current step (0 .. steps per sweep − 1)
    std::uint64_t steps_done = 0;
    std::uint64_t command_failures = 0;
    std::string last_failure;
    std::uint64_t limit_hits = 0;        ///< `!P` / `!T` while ready
    std::uint64_t limit_recoveries = 0;  ///< of which the axis was reset and the motion resumed
    /// One line: "capture continuous, sweep at 120.5°, PTU ready, tilt -3.7500° (software)".
    [[nodiscard]] std::string describe() const;
};

class SweepScheduler {
public:
    /// `ptu` must outlive the scheduler or be stopped first; completions that arrive after the
    /// scheduler is gone are ignored. Construct, use and destroy on the io thread (or while it
    /// is not running); status() and tilt_now() may be called from any thread.
    SweepScheduler(boost::asio::io_context& io, Clock& clock, PanTiltUnit& ptu, SchedulerOptions options,
                   SchedulerCallbacks callbacks = {});
    ~SweepScheduler();
    SweepScheduler(const SweepScheduler&) = delete;
    SweepScheduler& operator=(const SweepScheduler&) = delete;

    /// Starts in `mode`. Reads the driver's current state.
    void start(SchedulerMode mode = SchedulerMode::idle);
    /// Cancels the timers; issues nothing more (the pan is left as it is).
    void stop();

    void set_mode(SchedulerMode mode);
    /// New options (SIGHUP reload): the motion is re-planned; an invalid set is refused (the
    /// error is returned and reported through on_failure), the old one stays.
    Result<> set_options(const SchedulerOptions& options);

    /// The α in use. Tilt mode: command the tilt to the quantised −(α + τ₀) (await; "tilt moving"
    /// until it is there; again after every reconnect). Software mode: remembered only; the tilt
    /// is never touched (its position is read, TP, on every connect). α is 0 until the first
    /// call: give it the stored α before start().
    void apply_alpha(double alpha_rad);

    /// A UTM-30LX scan whose first ray was at `first_ray_host_ns`: step-and-scan counts the scans
    /// that began after the pan arrived at the step and whose pan angle the driver can give.
    void on_scan(std::int64_t first_ray_host_ns);
    /// The driver's state changes, forwarded by the daemon (from its StateSink: handled through
    /// the io queue, so commands are not issued from inside the driver's own state change).
    void on_ptu_state(ptu_d48e::State state);
    /// A `!P` / `!T` from the unit (its LimitSink, forwarded by the daemon): the sweep is cut, the
    /// axis reset (its position may be lost) and the mode's motion resumed, each reported.
    void on_limit(ptu::Axis axis);
    /// The capture side's own fault (LIDAR lost, a checksum burst...): the current sweep is
    /// interrupted and a new one starts.
    void interrupt_sweep(const std::string& reason);

    /// What the scheduler knows of the tilt, for every scan (status() without its strings).
    struct TiltNow {
        double commanded_rad = 0.0;  ///< last commanded and reached (or reported, in software mode); 0 until known
        bool known = false;
        bool moving = false;         ///< its own tilt move is under way
    };
    [[nodiscard]] TiltNow tilt_now() const;
    [[nodiscard]] SchedulerStatus status() const;

    struct Impl;

private:
    std::shared_ptr<Impl> impl_;
};

}  // namespace r2d::daemon
