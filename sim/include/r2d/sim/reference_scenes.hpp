// Reference scenes and installations the estimator tests and the calibration benchmarks share: the
// room of calibration.md §3.1, the degenerate ones (ceiling only, ceiling and floor), and sweeps of
// them by the simulator's rig (rig.hpp: the same forward model and range model r2dsim uses, every
// ray at its own time). No I/O.
#pragma once

#include "r2d/calib/rig_model.hpp"
#include "r2d/calib/sweep.hpp"
#include "r2d/common/units.hpp"
#include "r2d/sim/rig.hpp"
#include "r2d/sim/scene.hpp"

#include <vector>


namespace r2d::sim::reference {

using calib::RigInstallation;
using calib::Sweep;

inline double deg(double d) { return units::deg_to_rad(d); }
inline double to_deg(double r) { return units::rad_to_deg(r); }

/// The estimator tests' installation: the paper's 3.75° bias, a tilted scan plane and a few
/// centimetres of mount offset, a 15 mm range offset.
inline RigInstallation realistic_installation() {
    RigInstallation rig;
    rig.alpha_rad = deg(3.75);
    rig.gamma_rad = deg(0.5);
    rig.t_m = {0.020, -0.010, 0.0};
    rig.range_offset_m = 0.015;
    return rig;
}

/// Every parameter of the chain set (the tilt stage's lever arm and zero error, δt too): what a
/// test of the forward model or of the correction wants.
inline RigInstallation busy_installation() {
    RigInstallation rig;
    rig.alpha_rad = deg(3.75);
    rig.gamma_rad = deg(-0.6);
    rig.t_m = {0.021, -0.013, 0.0};
    rig.range_offset_m = 0.012;
    rig.latency_s = 0.004;
    rig.tilt_lever_arm_m = {0.0, 0.0, 0.05};
    rig.tilt_zero_error_rad = deg(0.2);
    return rig;
}

/// calibration.md §3.1: a 6 × 5 m room, the pan axis at its centre, the ceiling 2 m above the
/// LIDAR and the floor 1 m below. Returns the scene; the rig stands at (0, 0, 1).
inline Scene analysis_room(double ceiling_tilt_deg = 0.0, double ceiling_tilt_axis_deg = 0.0) {
    Room room;
    room.min_xy_m = {-3.0, -2.5};
    room.max_xy_m = {3.0, 2.5};
    room.height_m = 3.0;
    room.ceiling_tilt_deg = ceiling_tilt_deg;
    room.ceiling_tilt_axis_deg = ceiling_tilt_axis_deg;
    return Scene(room, {});
}

/// Only a ceiling within range: walls and floor are farther than the sensor's 30 m (the rig
/// stands 50 m up, the ceiling 2 m above it). γ and t cannot be observed here.
inline Scene ceiling_only_room() {
    Room room;
    room.min_xy_m = {-1000.0, -1000.0};
    room.max_xy_m = {1000.0, 1000.0};
    room.height_m = 52.0;
    return Scene(room, {});
}
inline constexpr double kCeilingOnlyRigHeightM = 50.0;

/// Ceiling and floor only (walls out of range): α observable, γ and t not.
inline Scene ceiling_and_floor_room() {
    Room room;
    room.min_xy_m = {-1000.0, -1000.0};
    room.max_xy_m = {1000.0, 1000.0};
    room.height_m = 3.0;
    return Scene(room, {});
}

/// A 360° sweep at 20°/s (720 scans, ~780k rays) of `scene` by `installation` standing at
/// (0, 0, rig_height_m), range noise `sigma_mm`, 1 mm quantisation, per-ray timing.
inline Sweep sweep_of(const Scene& scene, const RigInstallation& installation, double sigma_mm,
                      std::uint64_t seed = 1, double rig_height_m = 1.0, double travel_deg = 360.0) {
    SweepSpec spec;
    spec.rig.installation = installation;
    spec.rig.placement.pan_origin_m = {0.0, 0.0, rig_height_m};
    spec.range.sigma_mm = sigma_mm;
    spec.travel_rad = deg(travel_deg);
    spec.seed = seed;
    return synthesize_sweep(scene, spec);
}

/// A sweep of `scene` whose pan turns `travel_deg` at each of `speeds_deg_s` in turn (e.g. 180°
/// at 20°/s, then 180° at 40°/s): with two speeds δt is observable, with one it is a gauge.
/// Otherwise as sweep_of.
inline Sweep sweep_at_speeds(const Scene& scene, const RigInstallation& installation, double sigma_mm,
                             std::uint64_t seed, const std::vector<double>& speeds_deg_s, double travel_deg = 180.0,
                             double rig_height_m = 1.0) {
    SweepSpec spec;
    spec.rig.installation = installation;
    spec.rig.placement.pan_origin_m = {0.0, 0.0, rig_height_m};
    spec.range.sigma_mm = sigma_mm;
    spec.seed = seed;
    for (double speed : speeds_deg_s) spec.pan_profile.push_back({deg(speed), deg(travel_deg)});
    return synthesize_sweep(scene, spec);
}

}  // namespace r2d::sim::reference
