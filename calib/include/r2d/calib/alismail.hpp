// Alismail & Browning's self-calibration (calibration.md §5): the two coincident half sweeps of
// a 360° pan must describe the same scene. Point-to-plane residuals between the halves with
// adaptive normals and planarity weights, unique nearest-neighbour correspondences (nanoflann
// k-d tree), an inner LM (levenberg_marquardt.hpp), an outer re-association loop. No I/O.
#pragma once

#include "r2d/calib/levenberg_marquardt.hpp"
#include "r2d/calib/params.hpp"
#include "r2d/calib/sweep.hpp"

#include <vector>

namespace r2d::calib {

struct AlismailOptions {
    /// The parameters solved for; the others stay at the initial installation's values. The
    /// paper's pipeline solves γ, t_x, t_y with α from the bias stage; the 4-DOF default of
    /// calidar adds α.
    std::vector<Param> params{Param::gamma, Param::tx, Param::ty};
    double min_range_m = 0.3;
    double max_range_m = 30.0;
    int normals_k = 30;
    double max_neighbor_dist_sq_m2 = 0.25;
    int max_outer_iterations = 50;
    double rotation_tolerance_deg = 1e-4;
    double translation_tolerance_m = 1e-4;
    /// Points per half after uniform subsampling (0: all). calidar uses every point; a 360° UTM
    /// sweep has ~780k rays, far more than the normals need.
    int max_points_per_half = 60000;
    /// Residual against the plane through the normal's neighbourhood centroid, n1·(c1 − x2),
    /// instead of through the matched point, n1·(x1 − x2) (calidar; false). The matched point is
    /// picked for being close to x2, so its own noise is selected, and with range noise along
    /// the rays that biases γ and t_y by more than their σ (docs/r2dcalib.md); the centroid
    /// averages k points. c1 moves with p as x1 does (the offset c1 − x1 is frozen with the normals).
    bool residual_at_centroid = true;
    /// Outer-loop convergence (§5.6): every change below its tolerance above, or below this
    /// fraction of the parameter's σ: the unique nearest-neighbour association then only
    /// re-draws the noise, and can cycle at a fraction of σ without ever meeting 1e-4°.
    double sigma_tolerance = 0.25;
    /// Inner solve: calidar's 50 iterations; the pairs are re-drawn by the outer loop anyway, so
    /// a relative cost decrease below 1e-10 ends it.
    LmOptions lm{.max_iterations = 50, .cost_tolerance = 1e-10};
};

/// Runs the method from `initial`; the result's pipeline is "alismail". Fails with a reason on
/// too few points or correspondences, or a singular system; parameters the scene cannot
/// determine are reported unobservable (weak_parameter_shares), not invented.
[[nodiscard]] CalibrationResult alismail_calibrate(const Sweep& sweep, const RigInstallation& initial,
                                                   const AlismailOptions& options = {});

}  // namespace r2d::calib
