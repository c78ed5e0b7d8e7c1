// Between the bias stage (bias.cpp) and its change test (bias_change.cpp): the ceiling pairs of a
// whole sweep streamed in the form the change test needs, without storing them and without
// validating the sweep again when find_bias_angle already has. Not a public header.
#pragma once

#include "r2d/calib/bias.hpp"

#include <Eigen/Core>

#include <functional>

namespace r2d::calib::detail {

/// One ceiling pair: with A = (d1 − d2)·cos θ and B = (d1 + d2)·sin θ the paper's residual is
/// f(a) = A·cos a + B·sin a; w = 1/(cos²(θ−α) + cos²(θ+α)) at the extraction's α normalises its
/// noise (σ²/w).
struct PairTerms {
    Eigen::Index scan = 0;
    double a = 0.0;
    double b = 0.0;
    double w = 0.0;
    double pan_rad = 0.0;  ///< at the pair's mean ray time
};

/// ExtractRay (extract_ceiling_pairs) over every scan of `sweep`, which the caller has checked
/// (Sweep::check), at α and δρ: each accepted pair, scan by scan in order. False when the
/// options give no angle window.
bool visit_ceiling_pairs(const Sweep& sweep, double alpha_rad, double range_offset_m, const BiasOptions& options,
                         const std::function<void(const PairTerms&)>& visit);

/// test_bias_change on a sweep the caller has checked.
[[nodiscard]] BiasChange test_bias_change_checked(const Sweep& sweep, double alpha_rad, double range_offset_m,
                                                  const BiasOptions& options, const BiasChangeOptions& change);

}  // namespace r2d::calib::detail
