// The simulated rig: the UTM-30LX mounted on the PTU-D48E through the installation of
// calibration.md §2.2 (calib/rig_model.hpp is the one forward model), placed in the room.
//
// Two ways to use it:
//  - RigPose plugs the PTU's motion into the UTM-30LX device core: every beam is fired from the pose
//    the PTU has at that beam's own instant on the shared simulated clock (r2dsim does this).
//  - synthesize_sweep() produces a whole 360° sweep in process, with the same scene, range model
//    and chain, for estimator tests and benchmarks that must not open a socket.
// Pure: no I/O, no clock.
#pragma once

#include "r2d/calib/rig_model.hpp"
#include "r2d/calib/sweep.hpp"
#include "r2d/common/units.hpp"
#include "r2d/sim/ptu_device.hpp"
#include "r2d/sim/scene.hpp"

#include <Eigen/Geometry>

#include <cstdint>
#include <vector>

namespace r2d::sim {

/// Where the pan frame P stands in the room: the pan axis is vertical (world z), through
/// `pan_origin_m`; `pan_zero_yaw_rad` is the world azimuth of P's x axis (pan 0).
struct RigPlacement {
    Eigen::Vector3d pan_origin_m{0.0, 0.0, 1.0};
    double pan_zero_yaw_rad = 0.0;

    [[nodiscard]] Eigen::Isometry3d world_from_pan() const;
};

/// The truth of one simulated rig: its installation and where it stands.
struct RigTruth {
    calib::RigInstallation installation;
    RigPlacement placement;
};

/// One installation of a running rig and the simulated instant from which beams use it.
struct RigChange {
    std::int64_t from_ns = 0;
    calib::RigInstallation installation;
};

/// Appends a change to a history (RigPose's rule): `from_ns` earlier than the latest change is
/// moved up to it, a second change at the same instant replaces the first, and beyond
/// `max_entries` the oldest installation gives way to the next, which then covers from time 0.
void append_rig_change(std::vector<RigChange>& history, const calib::RigInstallation& installation,
                       std::int64_t from_ns, std::size_t max_entries);

/// The sensor pose at a simulated instant from the PTU's exact pan and tilt then (the encoder
/// values, before quantisation; the tilt-zero error is part of the installation). The latency
/// δt is not applied here: the device fires at the true times and stamps them δt late.
/// The installation may change while the rig runs (r2dsim's `rig set`): each beam is fired
/// through the installation in force at its own instant, so a scan that straddles a change
/// is split exactly at it, however late the device computes the scan.
class RigPose final : public PoseSource {
public:
    /// At most this many installations are kept; beyond it the oldest changes are merged away
    /// (beams that old were fired long ago).
    static constexpr std::size_t kMaxHistory = 4096;

    RigPose(PtuDevice& ptu, const RigTruth& truth) : ptu_(&ptu), truth_(truth), history_{{0, truth.installation}} {}
    /// Advances the PTU to `t_ns` (commands due by then take effect; its output stays queued for
    /// its own poll) and returns world_from_pan · pan_from_sensor(φ(t), τ(t)) through the
    /// installation in force at `t_ns`.
    [[nodiscard]] Pose pose_at(std::int64_t t_ns) override;
    /// The truth as it is now: the latest installation.
    [[nodiscard]] const RigTruth& truth() const noexcept { return truth_; }
    /// Beams fired at or after `from_ns` go through `installation`; earlier beams keep theirs.
    /// `from_ns` earlier than the latest change is moved up to it (time does not run back).
    void set_installation(const calib::RigInstallation& installation, std::int64_t from_ns);
    /// The installation beams fired at `t_ns` go through.
    [[nodiscard]] const calib::RigInstallation& installation_at(std::int64_t t_ns) const noexcept;
    /// Every installation so far, oldest first; the first is from simulated time 0.
    [[nodiscard]] const std::vector<RigChange>& history() const noexcept { return history_; }

private:
    PtuDevice* ptu_;
    RigTruth truth_;
    std::vector<RigChange> history_;
};

/// Pose of the sensor frame N in the world for pan φ and commanded tilt τ.
[[nodiscard]] Pose rig_sensor_pose(const RigTruth& truth, double pan_rad, double tilt_rad);

/// One stretch of a pan profile: the pan turns at `speed_rad_per_s` (signed) for `travel_rad` (> 0)
/// of pan travel.
struct PanSegment {
    double speed_rad_per_s = 0.0;
    double travel_rad = 0.0;
};

/// An in-process sweep (360° by default): constant pan speed or a profile of speeds, per-ray
/// timing, the sensor's range model.
struct SweepSpec {
    RigTruth rig;
    RangeModel range;                  ///< σ, 1 mm quantisation, error codes; range_offset_m is set from rig
    double pan_speed_rad_per_s = units::deg_to_rad(20.0);  ///< signed
    double pan_start_rad = 0.0;
    double travel_rad = 2.0 * 3.141592653589793;  ///< scans are generated until this much pan travel
    /// Non-empty: the pan follows these segments in order instead (pan_speed_rad_per_s and
    /// travel_rad are then unused), its speed changing at once from one to the next. Under one
    /// constant speed δt is a gauge of the pan zero; two speeds make it observable. All speeds
    /// must have one sign and be non-zero: a sweep pans one way.
    std::vector<PanSegment> pan_profile;
    double tilt_rad = 0.0;             ///< commanded tilt, held
    double scan_period_s = 0.025;
    double start_time_s = 0.0;         ///< true firing time of the first scan's step 0
    /// Pan angle reported per ray: round to the PTU's encoder positions (0 disables), plus
    /// Gaussian noise of `pan_sigma_rad` (also the sigma the sweep reports).
    double pan_quantum_rad = 0.0;
    double pan_sigma_rad = 0.0;
    std::uint64_t seed = 1;
    /// Changes of the installation during the sweep (a knock, a drift), oldest first, in true
    /// firing time on the sweep's clock (start_time_s's): a beam fired at or after a change's
    /// from_ns goes through its installation, earlier beams through rig.installation. The
    /// reported times keep rig.installation's latency.
    std::vector<RigChange> installation_changes;
};

/// The pan profile `spec` describes (its pan_profile, else one segment of pan_speed_rad_per_s
/// over travel_rad). Throws std::invalid_argument for a profile that does not pan one way.
[[nodiscard]] std::vector<PanSegment> pan_segments(const SweepSpec& spec);

/// Casts every ray of every scan at its true time (step i at t0 + i·T/ARES) from the true pose,
/// and records what a host would know: range (distance − δρ, noisy, quantised, NaN for error
/// codes), intensity, the reported time (stamp + i·T/ARES, i.e. late by δt), and the pan angle at
/// that reported time (quantised/noisy as asked). Epoch 0; stamp_s = the reported stamp.
[[nodiscard]] calib::Sweep synthesize_sweep(const Scene& scene, const SweepSpec& spec);

}  // namespace r2d::sim
