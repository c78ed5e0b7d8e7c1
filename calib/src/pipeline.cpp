#include "r2d/calib/pipeline.hpp"

#include "r2d/calib/correction.hpp"
#include "r2d/common/result.hpp"
#include "r2d/common/units.hpp"

#include <chrono>
#include <cmath>
#include <exception>
#include <string>

namespace r2d::calib {
namespace {

using Clock = std::chrono::steady_clock;
/// Fewer valid rays than this cannot hold a room's planes (the segmentation alone needs a few
/// thousand per plane); refuse before any stage runs.
constexpr Eigen::Index kMinValidRays = 1000;

double seconds_since(Clock::time_point start) {
    return std::chrono::duration<double>(Clock::now() - start).count();
}

CalibrationResult failed(Pipeline p, const RigInstallation& initial, std::string why) {
    CalibrationResult r = make_result(std::string(to_string(p)), initial);
    r.ok = false;
    r.failure = std::move(why);
    return r;
}

Result<> check_input(const Sweep& sweep, const RigInstallation& initial) {
    if (auto checked = sweep.check(); !checked) return fail("invalid sweep: " + checked.error().message);
    Eigen::Index valid = 0;
    for (Eigen::Index k = 0; k < sweep.ray_count(); ++k) valid += sweep.valid(k) ? 1 : 0;
    if (valid < kMinValidRays)
        return fail("too few valid rays: " + std::to_string(valid) + " (at least " + std::to_string(kMinValidRays) + ")");
    const double scalars[] = {initial.alpha_rad, initial.gamma_rad, initial.psi_rad, initial.range_offset_m,
                              initial.latency_s, initial.tilt_zero_error_rad};
    for (const double v : scalars)
        if (!std::isfinite(v)) return fail("the initial installation has a non-finite value");
    if (!initial.t_m.allFinite() || !initial.tilt_lever_arm_m.allFinite() || !initial.tilt_axis.allFinite() ||
        initial.tilt_axis.norm() == 0.0)
        return fail("the initial installation has a non-finite vector or a zero tilt axis");
    return {};
}

void add(CalibrationResult& r, std::string key, double value) { r.diagnostics.emplace_back(std::move(key), value); }

// Zeng et al.: α (and, with BiasOptions::fit_range_offset, δρ) from the bias stage (front,
// validated on followed), then Alismail & Browning for the rest with α and δρ held there.
PipelineOutcome run_paper(const Sweep& sweep, const RigInstallation& initial, const PipelineOptions& options) {
    PipelineOutcome out;
    BiasOptions bias_options = options.bias;
    // A range offset the caller already knows is part of the reading the pair residual needs
    // (with fit_range_offset only where the first gate is placed).
    if (bias_options.range_offset_m == 0.0) bias_options.range_offset_m = initial.range_offset_m;
    const BiasResult bias = find_bias_angle(sweep, bias_options);
    out.bias = bias;
    const auto bias_diagnostics = [&](CalibrationResult& r) {
        if (bias.front.ok) add(r, "alpha_front_deg", units::rad_to_deg(bias.front.alpha_rad));
        if (bias.followed.ok) add(r, "alpha_followed_deg", units::rad_to_deg(bias.followed.alpha_rad));
        if (bias.front.ok && bias.followed.ok)
            add(r, "alpha_front_minus_followed_deg", units::rad_to_deg(bias.alpha_front_minus_followed_rad));
        add(r, "e2_mm", bias.e2_m * 1000.0);
        add(r, "e2_excess_mm", bias.e2_excess_m * 1000.0);
        add(r, "bias_recomputes", bias.recomputes);
        add(r, "bias_pairs_used", bias.front.pairs_used);
        if (bias.front.ok) {
            add(r, "ceiling_height_m", bias.front.ceiling_height_m);
            if (bias.front.range_offset_fitted) {
                add(r, "drho_front_mm", bias.front.range_offset_m * 1000.0);
                add(r, "drho_variance_inflation", bias.front.range_offset_variance_inflation);
            }
        }
        if (bias.front.ok && bias.followed.ok && bias.front.range_offset_fitted) {
            add(r, "drho_followed_mm", bias.followed.range_offset_m * 1000.0);
            add(r, "drho_front_minus_followed_mm", bias.range_offset_front_minus_followed_m * 1000.0);
        }
    };
    if (!bias.ok) {
        out.result = failed(Pipeline::paper, initial, "bias stage: " + bias.failure);
        bias_diagnostics(out.result);
        return out;
    }
    RigInstallation with_alpha = initial;
    with_alpha.alpha_rad = bias.alpha_rad;
    // δρ likewise (the given one when the stage did not fit it): Alismail & Browning cannot
    // observe it (both halves shift alike, calibration.md §3.2), so it is held there.
    with_alpha.range_offset_m = bias.range_offset_m;
    AlismailOptions alismail = options.alismail;
    // α is the bias stage's, held: the paper's second step solves the mount offsets only.
    std::erase(alismail.params, Param::alpha);
    if (bias.front.range_offset_fitted) std::erase(alismail.params, Param::drho);
    CalibrationResult r = alismail_calibrate(sweep, with_alpha, alismail);
    r.pipeline = std::string(to_string(Pipeline::paper));
    if (!r.ok && !r.failure.empty()) r.failure = "Alismail stage: " + r.failure;
    // The α (and fitted δρ) entries are the bias stage's estimates (their own σ; the two stages'
    // covariance is not joint, so they are not in `covariance`).
    for (ParamEstimate& e : r.params) {
        if (e.param == Param::alpha) {
            e.value = bias.alpha_rad;
            e.sigma = bias.alpha_sigma_rad;
            e.estimated = true;
            e.observable = true;
        } else if (e.param == Param::drho && bias.front.range_offset_fitted) {
            e.value = bias.range_offset_m;
            e.sigma = bias.range_offset_sigma_m;
            e.estimated = true;
            e.observable = true;
        }
    }
    r.installation.alpha_rad = bias.alpha_rad;
    r.installation.range_offset_m = bias.range_offset_m;
    r.iterations += bias.front.iterations;
    bias_diagnostics(r);
    out.result = std::move(r);
    return out;
}

}  // namespace

std::string_view to_string(Pipeline p) noexcept {
    switch (p) {
        case Pipeline::uncalibrated: return "uncalibrated";
        case Pipeline::paper: return "paper";
        case Pipeline::joint: return "joint";
    }
    return "unknown";
}

std::optional<Pipeline> pipeline_from_name(std::string_view name) noexcept {
    for (Pipeline p : {Pipeline::uncalibrated, Pipeline::paper, Pipeline::joint})
        if (to_string(p) == name) return p;
    return std::nullopt;
}

PipelineOutcome run_pipeline(Pipeline pipeline, const Sweep& sweep, const RigInstallation& initial,
                             const PipelineOptions& options) {
    const auto start = Clock::now();
    PipelineOutcome out;
    if (Result<> ok = check_input(sweep, initial); !ok) {
        out.result = failed(pipeline, initial, ok.error().message);
        out.result.seconds = seconds_since(start);
        return out;
    }
    // The stages report bad data as results; anything they throw (a bug, memory) is still a
    // failed calibration to the caller, never an exception.
    try {
        switch (pipeline) {
            case Pipeline::uncalibrated:
                out.result = make_result(std::string(to_string(pipeline)), initial);
                out.result.ok = true;
                break;
            case Pipeline::paper: out = run_paper(sweep, initial, options); break;
            case Pipeline::joint: {
                JointResult joint = joint_calibrate(sweep, initial, options.joint);
                out.result = std::move(joint.result);
                out.result.pipeline = std::string(to_string(pipeline));
                out.planes = std::move(joint.planes);
                break;
            }
        }
    } catch (const std::exception& e) {
        out.result = failed(pipeline, initial, std::string(to_string(pipeline)) + " stage failed: " + e.what());
    }
    out.result.seconds = seconds_since(start);

    if (options.compute_metrics && out.result.ok) {
        const auto metrics_start = Clock::now();
        try {
            const Eigen::Matrix3Xd points = Corrector(sweep.geometry, out.result.installation).correct_sweep(sweep);
            const std::vector<PlaneSegment> segments = segment_planes(points, options.segment);
            out.metrics = quality_metrics(points, segments, options.metrics);
        } catch (const std::exception&) {
            // The calibration stands; only its quality could not be measured.
            out.metrics = {};
            add(out.result, "metrics_failed", 1.0);
        }
        add(out.result, "metrics_s", seconds_since(metrics_start));
    }
    return out;
}

}  // namespace r2d::calib
