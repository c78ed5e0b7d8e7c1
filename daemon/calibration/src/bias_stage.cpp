#include "r2d/daemon/bias_stage.hpp"

#include "r2d/common/log.hpp"
#include "r2d/daemon/protocol_objects.hpp"
#include "r2d/daemon/state_store.hpp"

#include <boost/asio/post.hpp>

#include <cmath>
#include <string>
#include <utility>

namespace r2d::daemon {

namespace {
const log::Logger& bias_stage_log() {
    static const log::Logger l("r2dlidard");
    return l;
}

/// The α history's entry for sweep `sweep_id`'s decision (NaN: the sweep gave no estimate).
AlphaRecord alpha_record(const BiasDecision& d, std::uint64_t sweep_id) {
    AlphaRecord record;
    record.unix_ns = unix_now_ns();
    record.sweep_id = sweep_id;
    record.alpha_rad =
        d.verdict == BiasVerdict::rejected && d.alpha_measured_rad == 0.0 ? std::nan("") : d.alpha_measured_rad;
    record.sigma_rad = std::isnan(record.alpha_rad) ? std::nan("") : d.alpha_measured_sigma_rad;
    record.accepted = d.accepted();
    record.reason = d.reason.empty() ? std::string(to_string(d.verdict)) : d.reason;
    return record;
}
std::optional<BiasChangeKind> change_kind(std::string_view text) {
    for (const BiasChangeKind k : {BiasChangeKind::confirmed, BiasChangeKind::cusum, BiasChangeKind::calibration})
        if (to_string(k) == text) return k;
    return std::nullopt;
}

/// The filter as the state file keeps it; the last change's time is the stage's to know.
OnlineAlphaState saved_filter(const BiasFilterState& f, std::int64_t last_change_unix_ns) {
    OnlineAlphaState o;
    o.unix_ns = unix_now_ns();
    o.alpha_rad = f.alpha_rad;
    o.sigma_rad = f.alpha_sigma_rad;
    o.rate_rad_per_s = f.rate_rad_per_s;
    o.sweeps_fused = f.sweeps_fused;
    if (const auto& c = f.last_change) {
        o.last_change_kind = std::string(to_string(c->kind));
        o.last_change_sweep = c->sweep;
        o.last_change_unix_ns = last_change_unix_ns;
        o.last_change_from_rad = c->from_rad;
        o.last_change_to_rad = c->to_rad;
    }
    return o;
}
}  // namespace

BiasStage::BiasStage(boost::asio::io_context& io, JobQueue& jobs, AppliedCalibration& applied, Estimator estimator,
                     OnlineBiasOptions options, calib::BiasOptions stage, Callbacks callbacks)
    : io_(io),
      jobs_(jobs),
      applied_(applied),
      estimator_(std::move(estimator)),
      online_(options, applied.installation().alpha_rad, applied.alpha_sigma_rad()),
      stage_(std::move(stage)),
      callbacks_(std::move(callbacks)) {
    resume_saved_filter();
}

void BiasStage::resume_saved_filter() {
    const std::optional<OnlineAlphaState>& saved = applied_.state().online_alpha;
    if (!saved) return;
    BiasFilterState f;
    f.alpha_rad = saved->alpha_rad;
    f.alpha_sigma_rad = saved->sigma_rad;
    f.rate_rad_per_s = saved->rate_rad_per_s;
    f.sweeps_fused = saved->sweeps_fused;
    if (const auto kind = change_kind(saved->last_change_kind))
        f.last_change = BiasChangeRecord{*kind, saved->last_change_sweep, saved->last_change_from_rad,
                                         saved->last_change_to_rad};
    last_change_unix_ns_ = saved->last_change_unix_ns;
    online_.restore(applied_.installation().alpha_rad, f);
    bias_stage_log().info("online α filter resumed from the state file: " + deg_text(f.alpha_rad) + " ± " +
                          deg_text(f.alpha_sigma_rad) + " over " + std::to_string(f.sweeps_fused) + " sweeps");
}

void BiasStage::reset(double alpha_rad, double alpha_sigma_rad, std::uint64_t sweep_id) {
    online_.reset(alpha_rad, alpha_sigma_rad,
                  BiasChangeRecord{BiasChangeKind::calibration, sweep_id, online_.filter_state().alpha_rad, alpha_rad});
    last_change_unix_ns_ = unix_now_ns();
    persist_filter();
}

void BiasStage::persist_filter() {
    const BiasFilterState f = online_.filter_state();
    applied_.set_online_alpha(f.initialised ? std::optional(saved_filter(f, last_change_unix_ns_)) : std::nullopt);
}

BiasStage::~BiasStage() = default;

void BiasStage::set_options(const OnlineBiasOptions& options, const calib::BiasOptions& stage) {
    online_.set_options(options);
    stage_ = stage;
}

void BiasStage::estimate(std::shared_ptr<const calib::Sweep> sweep, std::uint64_t sweep_id,
                         const std::vector<double>& tilts_rad) {
    if (tilts_rad.size() != 1) return;  // a complete sweep has one tilt; be safe
    calib::BiasOptions options = stage_;
    // The pair residual carries −2·δρ·sinθ·sinα: δρ is either known from the last full
    // calibration (which estimated it, σ ≈ 0.1 mm) or fitted from the pairs' sums here.
    options.range_offset_m = applied_.installation().range_offset_m;
    options.fit_range_offset = !applied_.range_offset_calibrated();
    const double tilt_rad = tilts_rad.front();
    // The filter's clock: the sweep's last scan, on the host's monotonic clock.
    const std::int64_t stamp_ns =
        sweep->scans.empty() ? sweep->epoch_ns : sweep->epoch_ns + std::llround(sweep->scans.back().stamp_s * 1e9);
    auto job = [this, estimator = estimator_, sweep = std::move(sweep), options, tilt_rad, stamp_ns, sweep_id,
                token = std::weak_ptr<int>(token_)] {
        calib::BiasResult result = estimator(*sweep, options);
        boost::asio::post(io_, [this, token, result = std::move(result), tilt_rad, stamp_ns, sweep_id] {
            if (!token.expired() && callbacks_.wanted()) decide(result, tilt_rad, stamp_ns, sweep_id);
        });
    };
    if (!jobs_.submit("bias " + std::to_string(sweep_id), std::move(job)))
        bias_stage_log().warn("sweep " + std::to_string(sweep_id) + ": no bias estimate, the worker is busy");
}

void BiasStage::decide(const calib::BiasResult& result, double tilt_rad, std::int64_t stamp_ns,
                       std::uint64_t sweep_id) {
    const BiasDecision d = online_.update(result, tilt_rad, stamp_ns, sweep_id);
    if (d.filter_step && d.filter_step->step == BiasFilterStep::changed) last_change_unix_ns_ = unix_now_ns();
    persist_filter();
    last_ = d;
    last_sweep_ = sweep_id;
    applied_.append_alpha(alpha_record(d, sweep_id));
    bias_stage_log().info("sweep " + std::to_string(sweep_id) + " bias: " + d.describe());
    callbacks_.publish(protocol::bias_event(sweep_id, d, tilt_rad, result.alpha_front_minus_followed_rad));
    if (d.changed()) {
        applied_.set_alpha(d.alpha_rad);
        callbacks_.alpha_changed();
    }
    applied_.save_soon();
}

}  // namespace r2d::daemon
