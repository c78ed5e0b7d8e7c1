// The pan speeds of a full calibration's sweeps ([calibration] pan_speeds_deg_s): sweep k of a run
// at entry k mod n. Under one constant speed the timing offset δt only shifts the pan zero; at two
// it turns the sweeps' points by different angles, which the joint pipeline can see. Between two
// speeds no sweep may be collected until the pan is steady at the new one (the pan model lags
// while the pan accelerates): the sweeps that complete meanwhile are skipped, and once the
// scheduler runs a steady sweep at the new speed the capture's sweep restarts there. When the
// run's sweeps are in, the pan returns to [scan] speed_deg_s. A run that would estimate δt also
// waits, for a while, for sweeps whose scan times have settled. Used on the io thread only.
#pragma once

#include "rig.hpp"

#include "r2d/common/log.hpp"
#include "r2d/daemon/clock.hpp"
#include "r2d/daemon/config.hpp"

#include <cstddef>
#include <functional>
#include <memory>
#include <optional>
#include <vector>

namespace r2d::daemon {

class CalibrationPans {
public:
    /// `config` is the daemon's (the pattern and the capture speed are read from it).
    CalibrationPans(const DaemonConfig& config, Rig& rig, Clock& clock);
    ~CalibrationPans();
    CalibrationPans(const CalibrationPans&) = delete;
    CalibrationPans& operator=(const CalibrationPans&) = delete;

    /// A run starts: the pan goes to the first sweep's speed. `allowed` says which speeds the PTU
    /// can do (the others are left out of the turn).
    void begin(const std::function<bool(double speed_deg_s)>& allowed);
    /// Whether a complete sweep counts for the run now (not while the pan changes speed).
    [[nodiscard]] bool collecting() const noexcept { return !settling_; }
    /// The run has `collected` sweeps; `more`: it wants another (at the next speed of the turn).
    void collected(std::size_t collected, bool more);
    /// The run is over (its sweeps are in, it ended or was cancelled): back to the capture speed.
    void end();
    /// Whether the pattern drives the pan now (a MODE speed then waits for the run's end).
    [[nodiscard]] bool active() const noexcept { return active_; }
    /// Whether a sweep whose scan times have not settled (calib::Sweep::scan_times_settled) is
    /// skipped: the run would estimate δt (the joint pipeline, two speeds in its turn) and has
    /// waited less than [calibration] timing_settle_wait_s for the times to settle.
    [[nodiscard]] bool waits_for_settled_times() const;

private:
    void go_to(double speed_deg_s);
    void poll_settled();
    [[nodiscard]] double capture_speed_deg_s() const noexcept { return config_.scan.speed_deg_s; }

    const DaemonConfig& config_;
    Rig& rig_;
    Clock& clock_;
    std::unique_ptr<Timer> settle_timer_;
    log::Logger logger_{"r2dlidard"};
    std::vector<double> speeds_deg_s_;    ///< this run's turn
    std::optional<double> pan_deg_s_;     ///< the scheduler's pan speed while a run drives it
    std::int64_t begun_ns_ = 0;           ///< when the run began
    bool active_ = false;
    bool settling_ = false;
};

}  // namespace r2d::daemon
