// Whether the bias α stayed one value through a sweep. A knock or a re-mount during a sweep makes
// its scans before and after disagree; the bias stage must then report the sweep, not average it.
//
// Each scan's ceiling pairs give that scan's own α_j (Gauss–Newton on the paper's residual, at the
// sweep's δρ). A ceiling leaning relative to the pan axis turns scan j's ceiling line by
// −(b_x·cos φ_j + b_y·sin φ_j), which is indistinguishable from α within the scan (bias.cpp), so
// under one α the α_j follow α − b_x·cos φ_j − b_y·sin φ_j plus noise. The test fits that model by
// weighted least squares and scans every change point k for a step in α from scan k on, by its
// t statistic with the lean fitted beside it: t_k = Δ̂_k/σ(Δ̂_k). The largest |t_k| over the change
// points is compared with a threshold. The per-pair noise comes from the scatter within scans, and
// the t's are scaled by the between-scan scatter where that is larger (pan jitter, a moving scene),
// so that structure the model lacks widens the test rather than firing it. No I/O.
#pragma once

#include "r2d/calib/bias.hpp"  // BiasOptions, BiasChangeOptions, BiasChange

namespace r2d::calib {

/// The test on every scan of `sweep`, with its pairs selected at `alpha_rad` and δρ
/// `range_offset_m` (the sweep's estimate), the angle window, gates and the lean model of
/// `options` (the lean terms only with fit_ceiling_tilt).
[[nodiscard]] BiasChange test_bias_change(const Sweep& sweep, double alpha_rad, double range_offset_m,
                                          const BiasOptions& options, const BiasChangeOptions& change = {});

}  // namespace r2d::calib
