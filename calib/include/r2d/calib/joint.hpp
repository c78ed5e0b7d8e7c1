// The joint stage, beyond the paper: every observable parameter (α, γ, t_x, t_y, δρ, and δt when
// the pan motion excites it) estimated on all planes of the scene at once, with a robust loss, a
// covariance, and an observability check that names what the scene cannot determine. A bounded
// global start (NLopt DIRECT-L then BOBYQA on a self-consistency cost, α ±10°, t ±100 mm) makes 5°
// and 50 mm of initial error converge; LM (levenberg_marquardt.hpp) finishes. No I/O.
#pragma once

#include "r2d/calib/levenberg_marquardt.hpp"
#include "r2d/calib/params.hpp"
#include "r2d/calib/planes.hpp"
#include "r2d/calib/sweep.hpp"

#include <Eigen/Core>

#include <vector>

namespace r2d::calib {

struct JointOptions {
    /// Candidates; those the scene or the motion cannot determine are dropped and reported.
    std::vector<Param> params{Param::alpha, Param::gamma, Param::tx, Param::ty, Param::drho, Param::latency};
    bool global_start = true;
    double alpha_bound_deg = 10.0;
    double gamma_bound_deg = 3.0;
    double t_bound_m = 0.1;
    double drho_bound_m = 0.05;
    /// Global start budget: rays per half sweep in its nearest-neighbour consistency cost, and
    /// the evaluations of DIRECT-L and of BOBYQA.
    int global_points_per_half = 4000;
    int global_evaluations = 300;
    int local_evaluations = 120;
    double min_range_m = 0.3;
    double max_range_m = 30.0;
    double huber_m = 0.03;           ///< robust loss scale on point-to-plane distances
    /// Rays used after uniform subsampling: about half of a 360° sweep, a trade of σ against
    /// time (docs/r2dcalib.md).
    int max_points = 400000;
    /// A parameter whose weak-direction share exceeds this is unobservable.
    double unobservable_share = 0.5;
    /// The re-segmenting outer loop re-solves anyway: a relative cost decrease below 1e-10 ends
    /// an LM run.
    LmOptions lm{.max_iterations = 50, .cost_tolerance = 1e-10};
};

struct JointResult {
    CalibrationResult result;        ///< pipeline "joint"
    std::vector<FittedPlane> planes; ///< the planes the parameters were fitted on, at the solution
};

[[nodiscard]] JointResult joint_calibrate(const Sweep& sweep, const RigInstallation& initial,
                                          const JointOptions& options = {});

}  // namespace r2d::calib
