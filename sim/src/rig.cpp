#include "r2d/sim/rig.hpp"

#include <algorithm>
#include <cmath>
#include <iterator>
#include <limits>
#include <stdexcept>

namespace r2d::sim {

Eigen::Isometry3d RigPlacement::world_from_pan() const {
    Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
    pose.linear() = Eigen::AngleAxisd(pan_zero_yaw_rad, Eigen::Vector3d::UnitZ()).toRotationMatrix();
    pose.translation() = pan_origin_m;
    return pose;
}

Pose rig_sensor_pose(const RigTruth& truth, double pan_rad, double tilt_rad) {
    const Eigen::Isometry3d world = truth.placement.world_from_pan() *
                                    calib::pan_from_sensor(pan_rad, tilt_rad, truth.installation);
    Pose pose;
    pose.position_m = world.translation();
    pose.orientation = Eigen::Quaterniond(world.linear());
    return pose;
}

Pose RigPose::pose_at(std::int64_t t_ns) {
    ptu_->advance_to(t_ns);
    if (history_.size() == 1) return rig_sensor_pose(truth_, ptu_->pan_rad_at(t_ns), ptu_->tilt_rad_at(t_ns));
    const RigTruth then{installation_at(t_ns), truth_.placement};
    return rig_sensor_pose(then, ptu_->pan_rad_at(t_ns), ptu_->tilt_rad_at(t_ns));
}

void append_rig_change(std::vector<RigChange>& history, const calib::RigInstallation& installation,
                       std::int64_t from_ns, std::size_t max_entries) {
    if (history.empty()) {
        history.push_back({0, installation});
        return;
    }
    from_ns = std::max(from_ns, history.back().from_ns);
    if (history.size() > 1 && from_ns == history.back().from_ns) history.back().installation = installation;
    else history.push_back({from_ns, installation});
    while (history.size() > std::max<std::size_t>(max_entries, 2)) {
        history.erase(history.begin());
        history.front().from_ns = 0;
    }
}

void RigPose::set_installation(const calib::RigInstallation& installation, std::int64_t from_ns) {
    append_rig_change(history_, installation, from_ns, kMaxHistory);
    truth_.installation = installation;
}

const calib::RigInstallation& RigPose::installation_at(std::int64_t t_ns) const noexcept {
    // The last change at or before t_ns; the first installation covers everything before.
    const auto it = std::upper_bound(history_.begin(), history_.end(), t_ns,
                                     [](std::int64_t t, const RigChange& c) { return t < c.from_ns; });
    return it == history_.begin() ? history_.front().installation : std::prev(it)->installation;
}

std::vector<PanSegment> pan_segments(const SweepSpec& spec) {
    if (spec.pan_profile.empty()) return {{spec.pan_speed_rad_per_s, spec.travel_rad}};
    const double sign = spec.pan_profile.front().speed_rad_per_s;
    for (const PanSegment& s : spec.pan_profile)
        if (!std::isfinite(s.speed_rad_per_s) || s.speed_rad_per_s == 0.0 || s.speed_rad_per_s * sign <= 0.0 ||
            !(s.travel_rad > 0.0) || !std::isfinite(s.travel_rad))
            throw std::invalid_argument("SweepSpec::pan_profile: every segment needs a non-zero speed of one sign "
                                        "and a finite travel > 0");
    return spec.pan_profile;
}

namespace {

/// The pan angle over time of a piecewise-constant speed profile: each segment starts where and
/// when the previous one ends; before the first and after the last, their speeds carry on.
class SweepPanProfile {
public:
    SweepPanProfile(const std::vector<PanSegment>& segments, double start_rad, double start_time_s, double period_s) {
        double t = start_time_s, pan = start_rad;
        for (const PanSegment& s : segments) {
            knots_.push_back({t, pan, s.speed_rad_per_s});
            if (s.speed_rad_per_s == 0.0) continue;
            t += s.travel_rad / std::abs(s.speed_rad_per_s);
            pan += std::copysign(s.travel_rad, s.speed_rad_per_s);
            periods_ += s.travel_rad / (std::abs(s.speed_rad_per_s) * period_s);
        }
    }
    /// Scans until the whole travel is covered (one for a pan at rest).
    [[nodiscard]] Eigen::Index scans() const {
        return periods_ == 0.0 ? 1 : static_cast<Eigen::Index>(std::ceil(periods_));
    }
    [[nodiscard]] double angle_rad(double t_s) const {
        std::size_t i = 0;
        while (i + 1 < knots_.size() && knots_[i + 1].t_s <= t_s) ++i;
        const Knot& k = knots_[i];
        return k.pan_rad + k.speed_rad_per_s * (t_s - k.t_s);
    }

private:
    struct Knot {
        double t_s, pan_rad, speed_rad_per_s;
    };
    std::vector<Knot> knots_;
    double periods_ = 0.0;  // the profile's duration in scan periods
};

}  // namespace

calib::Sweep synthesize_sweep(const Scene& scene, const SweepSpec& spec) {
    calib::Sweep sweep;
    const calib::ScanGeometry geometry = calib::ScanGeometry::utm30lx().with_scan_period_s(spec.scan_period_s);
    sweep.geometry = geometry;
    const SweepPanProfile profile(pan_segments(spec), spec.pan_start_rad, spec.start_time_s, spec.scan_period_s);
    const Eigen::Index scans = profile.scans();
    sweep.resize(scans);
    RangeModel model = spec.range;
    model.range_offset_m = spec.rig.installation.range_offset_m;
    Noise noise(spec.seed);
    Noise pan_noise(spec.seed ^ 0x70616e6e6f697365ull);
    const double latency = spec.rig.installation.latency_s;
    const auto pan_at = [&](double t_s) { return profile.angle_rad(t_s); };
    const std::int32_t first = geometry.first_step();
    // The truth a beam fired at t_s goes through: the latest change at or before it.
    std::vector<RigTruth> truths{spec.rig};
    for (const RigChange& change : spec.installation_changes) truths.push_back({change.installation, spec.rig.placement});
    const auto truth_at = [&](double t_s) -> const RigTruth& {
        std::size_t i = 0;
        while (i < spec.installation_changes.size() &&
               static_cast<double>(spec.installation_changes[i].from_ns) <= t_s * 1e9)
            ++i;
        return truths[i];
    };
    for (Eigen::Index s = 0; s < scans; ++s) {
        const double t0 = spec.start_time_s + static_cast<double>(s) * spec.scan_period_s;
        sweep.scans[static_cast<std::size_t>(s)] = calib::SweepScan{static_cast<std::uint64_t>(s), t0 + latency};
        for (std::int32_t step = first; step <= geometry.last_step(); ++step) {
            const Eigen::Index k = sweep.index(s, step);
            const double t_true = t0 + geometry.step_time_offset_s(step);
            const Pose pose = rig_sensor_pose(truth_at(t_true), pan_at(t_true), spec.tilt_rad);
            const Measurement m = measure(scene.cast(pose.position_m, pose.orientation * calib::beam_direction(geometry, step)),
                                          model, noise);
            const bool ok = m.range_mm >= model.dmin_mm && m.range_mm <= model.dmax_mm;
            sweep.range_m[k] = ok ? static_cast<double>(m.range_mm) / 1000.0 : std::numeric_limits<double>::quiet_NaN();
            sweep.intensity[k] = static_cast<std::uint16_t>(std::min<std::uint32_t>(m.intensity, 0xffff));
            sweep.time_s[k] = t_true + latency;
            double pan = pan_at(t_true + latency);
            if (spec.pan_quantum_rad > 0) pan = std::round(pan / spec.pan_quantum_rad) * spec.pan_quantum_rad;
            if (spec.pan_sigma_rad > 0) pan += spec.pan_sigma_rad * pan_noise.gaussian();
            sweep.pan_rad[k] = pan;
            sweep.pan_sigma_rad[k] = spec.pan_sigma_rad;
            sweep.tilt_rad[k] = spec.tilt_rad;
        }
    }
    return sweep;
}

}  // namespace r2d::sim
