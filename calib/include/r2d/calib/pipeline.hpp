// The calibration pipelines as r2dcalib, the daemon and the Monte Carlo benchmark run them, from
// one sweep and an initial installation (usually all zero):
//   uncalibrated  the initial installation, reported as is (the baseline of every comparison)
//   paper         Zeng et al.: the bias stage on scan_front validated on scan_followed (α, and
//                 with BiasOptions::fit_range_offset the range offset δρ from the same ceiling
//                 pairs, each with its σ), then Alismail & Browning for γ, t_x, t_y with α and δρ
//                 held at the bias stage's values (the halves' self-consistency cannot see δρ)
//   joint         the joint stage over every observable parameter
// Each result carries its quality metrics on the sweep corrected with its own estimate. No I/O.
#pragma once

#include "r2d/calib/alismail.hpp"
#include "r2d/calib/bias.hpp"
#include "r2d/calib/joint.hpp"
#include "r2d/calib/metrics.hpp"
#include "r2d/calib/params.hpp"
#include "r2d/calib/planes.hpp"
#include "r2d/calib/sweep.hpp"

#include <optional>
#include <string_view>

namespace r2d::calib {

enum class Pipeline : std::uint8_t { uncalibrated, paper, joint };
[[nodiscard]] std::string_view to_string(Pipeline p) noexcept;
[[nodiscard]] std::optional<Pipeline> pipeline_from_name(std::string_view name) noexcept;

struct PipelineOptions {
    BiasOptions bias;
    AlismailOptions alismail;
    JointOptions joint;
    SegmentOptions segment;
    MetricsOptions metrics;
    bool compute_metrics = true;
};

struct PipelineOutcome {
    CalibrationResult result;
    std::optional<BiasResult> bias;        ///< the paper pipeline's bias stage
    std::vector<FittedPlane> planes;       ///< the joint stage's planes
    QualityMetrics metrics;                ///< of the sweep corrected with result.installation
};

/// Runs `pipeline`. Input errors (a sweep that fails Sweep::check(), too few valid rays) give
/// result.ok = false with the reason; never an exception for bad data.
[[nodiscard]] PipelineOutcome run_pipeline(Pipeline pipeline, const Sweep& sweep, const RigInstallation& initial,
                                           const PipelineOptions& options = {});

}  // namespace r2d::calib
