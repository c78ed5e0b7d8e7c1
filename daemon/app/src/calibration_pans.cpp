#include "calibration_pans.hpp"

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <string>
#include <utility>

namespace r2d::daemon {

namespace {

using namespace std::chrono_literals;

/// How often a change of speed is checked for a steady pan (the scheduler's own progress period).
constexpr auto kSettlePoll = 50ms;

std::string speed_text(double deg_s) {
    char b[32];
    std::snprintf(b, sizeof b, "%.3g°/s", deg_s);
    return b;
}

}  // namespace

CalibrationPans::CalibrationPans(const DaemonConfig& config, Rig& rig, Clock& clock)
    : config_(config), rig_(rig), clock_(clock), settle_timer_(clock.make_timer()) {}

CalibrationPans::~CalibrationPans() { settle_timer_->cancel(); }

void CalibrationPans::begin(const std::function<bool(double)>& allowed) {
    end();
    speeds_deg_s_.clear();
    begun_ns_ = clock_.now_ns();
    // Step-and-scan rests the pan during each scan: there is no speed to vary.
    if (config_.scan.pattern != ScanPattern::continuous) return;
    for (const double v : config_.calibration.pan_speeds_deg_s) {
        if (allowed(v)) speeds_deg_s_.push_back(v);
        else logger_.warn("calibration: pan speed " + speed_text(v) + " is above the PTU's maximum; left out");
    }
    if (speeds_deg_s_.empty()) return;
    active_ = true;
    pan_deg_s_ = capture_speed_deg_s();
    go_to(speeds_deg_s_.front());
}

void CalibrationPans::collected(std::size_t collected, bool more) {
    if (!active_) return;
    if (!more) {
        end();
        return;
    }
    go_to(speeds_deg_s_[collected % speeds_deg_s_.size()]);
}

bool CalibrationPans::waits_for_settled_times() const {
    if (!active_ || config_.calibration.pipeline != CalibrationPipeline::joint) return false;
    const auto other_speed = std::find_if(speeds_deg_s_.begin(), speeds_deg_s_.end(),
                                          [&](double v) { return v != speeds_deg_s_.front(); });
    if (other_speed == speeds_deg_s_.end()) return false;  // δt a gauge: nothing to wait for
    const double waited_s = static_cast<double>(clock_.now_ns() - begun_ns_) * 1e-9;
    return waited_s < config_.calibration.timing_settle_wait_s;
}

void CalibrationPans::end() {
    settle_timer_->cancel();
    settling_ = false;
    active_ = false;
    const std::optional<double> was = std::exchange(pan_deg_s_, std::nullopt);
    // The capture speed may have changed meanwhile (a MODE speed waits for the run's end).
    if (!was || *was == capture_speed_deg_s()) return;
    if (auto set = rig_.set_speed(capture_speed_deg_s()); !set)
        logger_.error("calibration: the capture speed back: " + set.error().message);
    else
        rig_.restart_sweep();
}

void CalibrationPans::go_to(double speed_deg_s) {
    if (pan_deg_s_ && speed_deg_s == *pan_deg_s_) return;
    if (auto set = rig_.set_speed(speed_deg_s); !set) {
        // The sweeps go on at the speed the pan has: δt may then stay a gauge, which the
        // result reports.
        logger_.error("calibration: pan speed " + speed_text(speed_deg_s) + " refused: " + set.error().message);
        return;
    }
    pan_deg_s_ = speed_deg_s;
    logger_.info("calibration: pan speed " + speed_text(speed_deg_s) + " for the next sweep");
    settling_ = true;
    settle_timer_->start(kSettlePoll, [this] { poll_settled(); });
}

void CalibrationPans::poll_settled() {
    const SweepScheduler* scheduler = rig_.scheduler();
    const SchedulerStatus s = scheduler ? scheduler->status() : SchedulerStatus{};
    // The scheduler starts a sweep once the pan has held the commanded speed for its settle time.
    if (!(s.sweep_active && s.motion_steady && !s.tilt_moving)) {
        settle_timer_->start(kSettlePoll, [this] { poll_settled(); });
        return;
    }
    settling_ = false;
    rig_.restart_sweep();
}

}  // namespace r2d::daemon
