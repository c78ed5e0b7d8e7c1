#include "r2d/daemon/capture.hpp"

#include <sys/mman.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <mutex>
#include <numbers>
#include <utility>

namespace r2d::daemon {

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kHalfTurnRad = std::numbers::pi;
constexpr double kFullTurnRad = 2.0 * std::numbers::pi;
// The first guess of a sweep's scan count is capped so that a very slow pan cannot reserve
// gigabytes up front; the arrays grow by half when a sweep needs more.
constexpr Eigen::Index kMaxInitialSweepScans = 4096;

bool same_geometry(const calib::ScanGeometry& a, const calib::ScanGeometry& b) noexcept {
    const calib::PpValues &p = a.pp(), &q = b.pp();
    return p.dmin_mm == q.dmin_mm && p.dmax_mm == q.dmax_mm && p.ares == q.ares && p.amin == q.amin &&
           p.amax == q.amax && p.afrt == q.afrt && p.scan_rpm == q.scan_rpm && a.scan_period_s() == b.scan_period_s();
}

std::string format_rad(double rad) {
    char buf[64];
    std::snprintf(buf, sizeof buf, "%.6g rad (%.4g deg)", rad, rad * 180.0 / std::numbers::pi);
    return buf;
}

template <typename Array>
void grow_to(Array& a, Eigen::Index size) {
    a.conservativeResize(size);
}

// Asks for transparent huge pages on the 2 MiB-aligned interior of a large buffer about to be
// filled scan by scan: one fault per 2 MiB instead of one per 4 KiB. A hint; ignored where THP
// is off ("never") or unsupported.
void advise_huge_pages(const void* data, std::size_t bytes) noexcept {
#ifdef MADV_HUGEPAGE
    constexpr std::uintptr_t kHuge = std::uintptr_t{2} << 20;
    const auto start = reinterpret_cast<std::uintptr_t>(data);
    const std::uintptr_t begin = (start + kHuge - 1) & ~(kHuge - 1);
    const std::uintptr_t end = (start + bytes) & ~(kHuge - 1);
    if (end > begin) (void)::madvise(reinterpret_cast<void*>(begin), end - begin, MADV_HUGEPAGE);
#else
    (void)data;
    (void)bytes;
#endif
}

template <typename Array>
void advise_huge_pages(const Array& a) noexcept {
    advise_huge_pages(a.data(), static_cast<std::size_t>(a.size()) * sizeof(typename Array::Scalar));
}

void advise_huge_pages(const calib::Sweep& s) noexcept {
    advise_huge_pages(s.range_m);
    advise_huge_pages(s.intensity);
    advise_huge_pages(s.time_s);
    advise_huge_pages(s.pan_rad);
    advise_huge_pages(s.pan_sigma_rad);
    advise_huge_pages(s.tilt_rad);
}

}  // namespace

static_assert(kIncompleteReasonCount == static_cast<std::size_t>(IncompleteReason::too_long) + 1,
              "kIncompleteReasonCount must follow the enum");

std::string_view to_string(IncompleteReason r) noexcept {
    switch (r) {
        case IncompleteReason::lost_scans: return "lost_scans";
        case IncompleteReason::reconnect: return "reconnect";
        case IncompleteReason::no_pan: return "no_pan";
        case IncompleteReason::pan_stopped: return "pan_stopped";
        case IncompleteReason::pan_reversed: return "pan_reversed";
        case IncompleteReason::tilt_changed: return "tilt_changed";
        case IncompleteReason::geometry_changed: return "geometry_changed";
        case IncompleteReason::bad_scan: return "bad_scan";
        case IncompleteReason::interrupted: return "interrupted";
        case IncompleteReason::restarted: return "restarted";
        case IncompleteReason::too_long: return "too_long";
    }
    return "unknown";
}

// ---- PanCurve --------------------------------------------------------------------------------

PanCurve PanCurve::through(std::int64_t t_a_ns, const ptu_d48e::PanEstimate& a, std::int64_t t_b_ns,
                           const ptu_d48e::PanEstimate& b, std::int64_t t_c_ns,
                           const ptu_d48e::PanEstimate& c) noexcept {
    PanCurve curve;
    curve.middle_ns_ = t_b_ns;
    curve.ta_s_ = static_cast<double>(t_a_ns - t_b_ns) * 1e-9;
    curve.tc_s_ = static_cast<double>(t_c_ns - t_b_ns) * 1e-9;
    // Newton's divided differences on the nodes (b, a, c), differences of the unwrapped angles
    // first so that a large unwrapped value (many turns) costs no precision.
    const double fa = a.unwrapped_rad - b.unwrapped_rad, fc = c.unwrapped_rad - b.unwrapped_rad;
    const double d_ba = fa / curve.ta_s_;
    const double d_ac = (fc - fa) / (curve.tc_s_ - curve.ta_s_);
    curve.c0_ = b.unwrapped_rad;
    curve.c1_ = d_ba;
    curve.c2_ = (d_ac - d_ba) / curve.tc_s_;
    curve.sa_ = a.sigma_rad;
    curve.sb_ = b.sigma_rad;
    curve.sc_ = c.sigma_rad;
    return curve;
}

double PanCurve::sigma_rad(double t_s) const noexcept {
    if (t_s <= 0.0) {
        const double w = std::clamp(t_s / ta_s_, 0.0, 1.0);
        return sb_ + w * (sa_ - sb_);
    }
    const double w = std::clamp(t_s / tc_s_, 0.0, 1.0);
    return sb_ + w * (sc_ - sb_);
}

ScanTilt choose_scan_tilt(const CommandedTilt& commanded, const std::optional<ptu_d48e::TiltEstimate>& model,
                          double tilt_rad_per_count) {
    if (commanded.moving || (model && !model->still)) {
        if (!model) return ScanTilt::unknown();
        return ScanTilt::measured(model->angle_rad, false);
    }
    if (model && (!commanded.known || std::abs(model->angle_rad - commanded.tilt_rad) >= 0.5 * tilt_rad_per_count))
        return ScanTilt::measured(model->angle_rad, true);
    return ScanTilt(commanded.tilt_rad);
}

// ---- CapturePipeline -------------------------------------------------------------------------

struct CapturePipeline::Active {
    SweepInfo info;
    calib::ScanGeometry geometry = calib::ScanGeometry::utm30lx();
    double tilt_rad = 0.0;
    TiltSource tilt_source = TiltSource::commanded;
    double start_centre_rad = 0.0;
    double last_centre_rad = 0.0;
    std::optional<std::int64_t> stall_since_ns;
    SweepHalf half = SweepHalf::front;
    std::shared_ptr<CloudFrame> half_frame;  ///< the half in progress (null: not publishing)
    std::size_t half_scans = 0;
    std::unique_ptr<calib::Sweep> sweep;     ///< the raw rays (null: not assembling)
    Eigen::Index sweep_capacity_scans = 0;   ///< the arrays' size in scans (>= sweep->scans.size())
};

// Spare buffers, returned by the deleters of the shared_ptrs the pipeline hands out. Those run
// on whichever thread drops the last reference, hence the mutex.
struct CapturePipeline::Pool {
    std::mutex mutex;
    std::vector<std::vector<CloudPoint>> points;
    static constexpr std::size_t kSparePoints = 2;

    Pool() { points.reserve(kSparePoints); }
    void put_points(std::vector<CloudPoint>&& v) noexcept {
        v.clear();
        const std::lock_guard lock(mutex);
        if (points.size() < kSparePoints) points.push_back(std::move(v));  // capacity reserved: no throw
    }
    std::vector<CloudPoint> take_points() noexcept {
        const std::lock_guard lock(mutex);
        if (points.empty()) return {};
        std::vector<CloudPoint> v = std::move(points.back());
        points.pop_back();
        return v;
    }
};

CapturePipeline::CapturePipeline(CaptureOptions options, Sinks sinks)
    : options_(std::move(options)), sinks_(std::move(sinks)), pool_(std::make_shared<Pool>()) {}
CapturePipeline::~CapturePipeline() = default;
CapturePipeline::CapturePipeline(CapturePipeline&&) noexcept = default;
CapturePipeline& CapturePipeline::operator=(CapturePipeline&&) noexcept = default;

void CapturePipeline::set_installation(const calib::RigInstallation& installation,
                                       std::uint64_t calibration_version) {
    pending_installation_ = installation;
    pending_version_ = calibration_version;
    corrector_stale_ = true;
}

std::optional<SweepProgress> CapturePipeline::progress() const {
    if (!active_) return std::nullopt;
    SweepProgress p;
    p.id = active_->info.id;
    p.half = active_->half;
    p.scan_count = active_->info.scan_count;
    p.pan_travel_rad = std::abs(active_->last_centre_rad - active_->start_centre_rad);
    return p;
}

void CapturePipeline::interrupt(const std::string& reason) { fault(IncompleteReason::interrupted, reason); }

void CapturePipeline::restart() { fault(IncompleteReason::restarted, "restarted"); }

Result<> CapturePipeline::validate(const utm30lx::Scan& scan) const {
    if (!scan.geometry) return r2d::fail("scan " + std::to_string(scan.seq) + " has no geometry");
    const calib::ScanGeometry& g = *scan.geometry;
    if (scan.cluster == 0 || scan.cluster % 2 == 0)
        // An even cluster's centre falls between two steps, which the per-step grid of the
        // correction and of calib::Sweep cannot represent without a half-step angle error.
        return r2d::fail("scan " + std::to_string(scan.seq) + ": cluster " + std::to_string(scan.cluster) +
                         " is not supported (the capture needs an odd cluster, normally 1)");
    if (scan.start_step > scan.end_step || scan.start_step < g.first_step() || scan.end_step > g.last_step())
        return r2d::fail("scan " + std::to_string(scan.seq) + ": steps " + std::to_string(scan.start_step) + ".." +
                         std::to_string(scan.end_step) + " outside the geometry's " + std::to_string(g.first_step()) + ".." +
                         std::to_string(g.last_step()));
    const std::size_t expected =
        (static_cast<std::size_t>(scan.end_step - scan.start_step) + scan.cluster) / scan.cluster;
    if (scan.ranges_mm.size() != expected)
        return r2d::fail("scan " + std::to_string(scan.seq) + ": " + std::to_string(scan.ranges_mm.size()) + " ranges for " +
                         std::to_string(expected) + " clusters");
    if (!scan.intensities.empty() && scan.intensities.size() != scan.ranges_mm.size())
        return r2d::fail("scan " + std::to_string(scan.seq) + ": " + std::to_string(scan.intensities.size()) +
                         " intensities for " + std::to_string(scan.ranges_mm.size()) + " ranges");
    if (!(scan.step_period_ns > 0.0) || !std::isfinite(scan.step_period_ns) ||
        scan.step_period_ns * g.pp().ares > 1e10)
        return r2d::fail("scan " + std::to_string(scan.seq) + ": step period " + std::to_string(scan.step_period_ns) +
                         " ns is not plausible");
    return {};
}

void CapturePipeline::ensure_corrector(const std::shared_ptr<const calib::ScanGeometry>& geometry) {
    const bool geometry_changed =
        !corrector_ || (geometry != corrector_geometry_ && !same_geometry(*geometry, corrector_->geometry()));
    if (!geometry_changed && !corrector_stale_) return;
    corrector_.emplace(*geometry, pending_installation_);
    corrector_geometry_ = geometry;
    applied_version_ = pending_version_;
    corrector_stale_ = false;
    const Eigen::Index steps = geometry->step_count();
    if (range_m_.size() != steps) {
        range_m_.resize(steps);
        pan_true_rad_.resize(steps);
        pan_reported_rad_.resize(steps);
        pan_sigma_rad_.resize(steps);
        intensity_.resize(steps);
        time_ns_.resize(steps);
        points_m_.resize(3, steps);
    }
}

void CapturePipeline::fault(IncompleteReason reason, std::string detail) {
    if (!active_) return;
    Active& a = *active_;
    const std::string text = std::string(to_string(reason)) + ": " + detail;
    finish_half(false, text);
    a.info.complete = false;
    a.info.reason = reason;
    a.info.incomplete_reason = text;
    ++counters_.sweeps_incomplete;
    ++counters_.sweeps_incomplete_by_reason[static_cast<std::size_t>(reason)];
    const SweepInfo info = std::move(a.info);
    active_.reset();
    if (sinks_.on_sweep_incomplete) sinks_.on_sweep_incomplete(info);
}

void CapturePipeline::finish_half(bool complete, const std::string& reason) {
    Active& a = *active_;
    if (!a.half_frame || a.half_scans == 0) return;
    std::shared_ptr<CloudFrame> frame = std::move(a.half_frame);
    frame->complete = complete;
    frame->incomplete_reason = complete ? std::string() : reason;
    // The next half's capacity hint: a complete half's size (an interrupted one says nothing).
    if (complete) last_half_points_ = frame->points.size();
    if (complete) ++counters_.half_sweeps_complete;
    else ++counters_.half_sweeps_incomplete;
    a.half_scans = 0;
    if (sinks_.on_half_sweep) sinks_.on_half_sweep(std::move(frame));
}

std::shared_ptr<CloudFrame> CapturePipeline::new_half_frame(std::size_t reserve_points) {
    if (!options_.recycle_buffers) {
        auto frame = std::make_shared<CloudFrame>();
        frame->points.reserve(reserve_points);
        if (options_.huge_pages) advise_huge_pages(frame->points.data(), frame->points.capacity() * sizeof(CloudPoint));
        return frame;
    }
    std::shared_ptr<CloudFrame> frame(new CloudFrame, [pool = pool_](CloudFrame* f) {
        pool->put_points(std::move(f->points));
        delete f;
    });
    frame->points = pool_->take_points();
    frame->points.reserve(reserve_points);
    if (options_.huge_pages) advise_huge_pages(frame->points.data(), frame->points.capacity() * sizeof(CloudPoint));
    return frame;
}

void CapturePipeline::finish_sweep() {
    Active& a = *active_;
    finish_half(true, {});
    a.info.complete = true;
    ++counters_.sweeps_complete;
    last_sweep_scans_ = a.info.scan_count;
    std::unique_ptr<calib::Sweep> sweep = std::move(a.sweep);
    const SweepInfo info = std::move(a.info);
    active_.reset();
    if (sweep) {
        // Shrinking a large block is a realloc in place (no copy of the rays).
        const Eigen::Index n = sweep->ray_count();
        grow_to(sweep->range_m, n);
        grow_to(sweep->intensity, n);
        grow_to(sweep->time_s, n);
        grow_to(sweep->pan_rad, n);
        grow_to(sweep->pan_sigma_rad, n);
        grow_to(sweep->tilt_rad, n);
        if (sinks_.on_sweep) sinks_.on_sweep(std::shared_ptr<const calib::Sweep>(std::move(sweep)), info);
    }
}

void CapturePipeline::start_sweep(const utm30lx::Scan& scan, const ScanTilt& tilt, double centre_rad,
                                  double rate_rad_per_s) {
    if (!tilt.at_rest) return;
    const double tilt_rad = tilt.tilt_rad;
    active_ = std::make_unique<Active>();
    Active& a = *active_;
    const calib::ScanGeometry& g = *scan.geometry;
    a.geometry = g;
    a.tilt_rad = tilt_rad;
    a.tilt_source = tilt.source;
    a.start_centre_rad = a.last_centre_rad = centre_rad;
    a.info.id = next_sweep_id_++;
    a.info.first_seq = a.info.last_seq = scan.seq;
    a.info.pan_direction = rate_rad_per_s > 0.0 ? 1 : (rate_rad_per_s < 0.0 ? -1 : 0);
    a.info.tilts_rad.push_back(tilt_rad);
    a.info.stamp_ns = scan.host_step0_ns;
    a.info.calibration_version_first = applied_version_;

    const double period_s = scan.step_period_ns * g.pp().ares * 1e-9;
    // Capacity from the pan rate (5% and 8 scans of margin), else the last sweep's length.
    const double by_rate = kFullTurnRad / (std::abs(rate_rad_per_s) * period_s) * 1.05 + 8.0;
    const bool rate_known = std::abs(rate_rad_per_s) > 0.0 && by_rate < static_cast<double>(kMaxInitialSweepScans);
    Eigen::Index expected_scans = rate_known ? static_cast<Eigen::Index>(std::ceil(by_rate))
                                             : static_cast<Eigen::Index>(last_sweep_scans_);
    if (expected_scans <= 0 || expected_scans > kMaxInitialSweepScans)
        expected_scans = std::abs(rate_rad_per_s) > 0.0 ? kMaxInitialSweepScans : 1024;

    if (options_.publish_half_sweeps) {
        const std::size_t guess = rate_known || last_half_points_ == 0
                                      ? static_cast<std::size_t>(expected_scans / 2 + 1) * static_cast<std::size_t>(g.step_count())
                                      : last_half_points_ + last_half_points_ / 16;
        a.half_frame = new_half_frame(guess);
    }
    if (options_.assemble_sweeps) {
        // Fresh arrays per sweep: a spare of a handed-over sweep would have been shrunk to its
        // scan count, and growing it again copies the rays (realloc), which costs more than the
        // page faults it saves.
        const Eigen::Index steps = g.step_count();
        const Eigen::Index capacity = expected_scans;
        a.sweep = std::make_unique<calib::Sweep>();
        calib::Sweep& s = *a.sweep;
        // The measured scan period (the clock model's), not SCAN's nominal 60/rpm.
        s.geometry = g.with_scan_period_s(period_s);
        s.epoch_ns = scan.host_step0_ns;
        s.scans.reserve(static_cast<std::size_t>(capacity));
        // Uninitialised: every slot of a scan is written when the scan is appended.
        const Eigen::Index n = capacity * steps;
        s.range_m.resize(n);
        s.intensity.resize(n);
        s.time_s.resize(n);
        s.pan_rad.resize(n);
        s.pan_sigma_rad.resize(n);
        s.tilt_rad.resize(n);
        if (options_.huge_pages) advise_huge_pages(s);
        a.sweep_capacity_scans = capacity;
    }
}

void CapturePipeline::append_to_sweep(const utm30lx::Scan& scan, double tilt_rad) {
    Active& a = *active_;
    calib::Sweep& s = *a.sweep;
    const Eigen::Index steps = s.steps_per_scan();
    const Eigen::Index index = s.scan_count();
    if (index >= a.sweep_capacity_scans) {
        // More scans than the pan rate at the start predicted: grow, keeping the rays so far.
        const Eigen::Index capacity = a.sweep_capacity_scans + a.sweep_capacity_scans / 2 + 16;
        const Eigen::Index n = capacity * steps;
        grow_to(s.range_m, n);
        grow_to(s.intensity, n);
        grow_to(s.time_s, n);
        grow_to(s.pan_rad, n);
        grow_to(s.pan_sigma_rad, n);
        grow_to(s.tilt_rad, n);
        if (options_.huge_pages) advise_huge_pages(s);
        a.sweep_capacity_scans = capacity;
    }
    s.scans.push_back(calib::SweepScan{scan.seq, static_cast<double>(scan.host_step0_ns - s.epoch_ns) * 1e-9});
    s.scan_times_settled = s.scan_times_settled && scan.timing_settled;
    const Eigen::Index first = index * steps;
    s.range_m.segment(first, steps) = range_m_;
    s.intensity.segment(first, steps) = intensity_;
    s.time_s.segment(first, steps) = (time_ns_ - s.epoch_ns).cast<double>() * 1e-9;
    s.pan_rad.segment(first, steps) = pan_reported_rad_;
    s.pan_sigma_rad.segment(first, steps) = pan_sigma_rad_;
    s.tilt_rad.segment(first, steps).setConstant(tilt_rad);
}

/// Where value `i` of `scan` falls on the step grid that starts at `first_step`.
static Eigen::Index grid_index(const utm30lx::Scan& scan, std::size_t i, std::int32_t first_step) {
    return scan.start_step + static_cast<Eigen::Index>(i) * scan.cluster + (scan.cluster - 1) / 2 - first_step;
}

void CapturePipeline::check_continuity(const utm30lx::Scan& scan) {
    const calib::ScanGeometry& g = *scan.geometry;
    if (have_previous_) {
        if (scan.connection != previous_connection_) {
            fault(IncompleteReason::reconnect, "scan " + std::to_string(scan.seq) + " is from connection " +
                                                   std::to_string(scan.connection) + ", the sweep from " +
                                                   std::to_string(previous_connection_));
        } else {
            std::uint64_t missed = 0;
            std::string why;
            if (scan.seq <= previous_seq_) {
                why = "seq " + std::to_string(scan.seq) + " after " + std::to_string(previous_seq_);
                missed = std::numeric_limits<std::uint64_t>::max();
            } else {
                missed = scan.seq - previous_seq_ - 1;
                const double period_ms = scan.step_period_ns * g.pp().ares * 1e-6 * (options_.sensor_interval + 1.0);
                if (scan.sensor_stamp_ms <= previous_stamp_ms_) {
                    why = "sensor stamp " + std::to_string(scan.sensor_stamp_ms) + " ms after " +
                          std::to_string(previous_stamp_ms_) + " ms";
                    missed = std::numeric_limits<std::uint64_t>::max();
                } else {
                    const double periods =
                         static_cast<double>(scan.sensor_stamp_ms - previous_stamp_ms_) / period_ms;
                    const auto by_stamp = static_cast<std::uint64_t>(std::max(0.0, std::round(periods) - 1.0));
                    if (by_stamp > missed) {
                         missed = by_stamp;
                         why = "sensor stamp " + std::to_string(scan.sensor_stamp_ms) + " ms after " +
                              std::to_string(previous_stamp_ms_) + " ms (" + std::to_string(missed) + " missing)";
                    } else if (missed > 0) {
                         why = "seq " + std::to_string(scan.seq) + " after " + std::to_string(previous_seq_) + " (" +
                              std::to_string(missed) + " missing)";
                    }
                }
            }
            if (missed != std::numeric_limits<std::uint64_t>::max()) counters_.missed_scans += missed;
            if (missed > options_.max_missed_scans) fault(IncompleteReason::lost_scans, why);
            else if (active_) active_->info.missed_scans += missed;
        }
    }
    have_previous_ = true;
    previous_seq_ = scan.seq;
    previous_connection_ = scan.connection;
    previous_stamp_ms_ = scan.sensor_stamp_ms;
}

std::optional<CapturePipeline::ScanPan> CapturePipeline::scan_pan(const utm30lx::Scan& scan, const PanAt& pan_at) {
    const calib::ScanGeometry& g = *scan.geometry;
    const std::int32_t first_step = g.first_step();
    const auto step_ns = [&](std::int32_t step) {
        return scan.host_step0_ns + static_cast<std::int64_t>(step * scan.step_period_ns + 0.5);
    };
    const std::int32_t middle_step = first_step + (g.last_step() - first_step) / 2;
    const std::int64_t t_a = step_ns(first_step), t_b = step_ns(middle_step), t_c = step_ns(g.last_step());
    const std::optional<ptu_d48e::PanEstimate> ea = pan_at ? pan_at(t_a) : std::nullopt;
    const std::optional<ptu_d48e::PanEstimate> eb = pan_at ? pan_at(t_b) : std::nullopt;
    const std::optional<ptu_d48e::PanEstimate> ec = pan_at ? pan_at(t_c) : std::nullopt;
    std::string pan_problem;
    if (!ea || !eb || !ec || t_a >= t_b || t_b >= t_c) {
        pan_problem = "no pan estimate for scan " + std::to_string(scan.seq);
    } else {
        const double worst = std::max({ea->sigma_rad, eb->sigma_rad, ec->sigma_rad});
        if (!(worst <= options_.max_pan_sigma_rad))
            pan_problem = "pan sigma " + format_rad(worst) + " above " + format_rad(options_.max_pan_sigma_rad) +
                          " in scan " + std::to_string(scan.seq);
        else if (!std::isfinite(ea->unwrapped_rad) || !std::isfinite(eb->unwrapped_rad) || !std::isfinite(ec->unwrapped_rad))
            pan_problem = "pan estimate not finite in scan " + std::to_string(scan.seq);
    }
    if (!pan_problem.empty()) {
        ++counters_.pan_misses;
        previous_pan_ok_ = false;
        fault(IncompleteReason::no_pan, pan_problem);
        return std::nullopt;
    }
    ScanPan pan{PanCurve::through(t_a, *ea, t_b, *eb, t_c, *ec), *eb, t_b};
    if (options_.check_pan_interpolation) {
        const std::int64_t t_q = step_ns(first_step + (middle_step - first_step) / 2);
        if (const auto eq = pan_at(t_q)) {
            const double error = std::abs(pan.curve.unwrapped_rad(pan.curve.seconds_from_middle(t_q)) - eq->unwrapped_rad);
            ++counters_.pan_interpolation_checks;
            counters_.pan_interpolation_max_error_rad = std::max(counters_.pan_interpolation_max_error_rad, error);
            if (eq->sigma_rad > 0.0)
                counters_.pan_interpolation_max_error_sigma =
                    std::max(counters_.pan_interpolation_max_error_sigma, error / eq->sigma_rad);
        }
    }
    return pan;
}

void CapturePipeline::follow_pan(const utm30lx::Scan& scan, const ScanTilt& tilt, const ScanPan& pan) {
    const double centre_rad = pan.centre.unwrapped_rad;
    const double rate = pan.centre.rate_rad_per_s;
    // The model restarts its unwrapping after a gap in its samples: a jump by whole turns of the
    // unwrapped angle that the wrapped one does not show.
    if (active_ && previous_pan_ok_) {
        const double d_unwrapped = centre_rad - previous_centre_rad_;
        const double d_wrapped = ptu_d48e::wrap_pi(pan.centre.angle_rad - previous_centre_wrapped_rad_);
        if (std::abs(d_unwrapped - d_wrapped) > 1.0)
            fault(IncompleteReason::no_pan, "the pan model restarted (unwrapped angle jumped by " +
                                                format_rad(d_unwrapped - d_wrapped) + ")");
    }
    previous_pan_ok_ = true;
    previous_centre_rad_ = centre_rad;
    previous_centre_wrapped_rad_ = pan.centre.angle_rad;

    // ---- motion: direction, reversal, stall ----
    const bool moving = options_.min_pan_rate_rad_per_s <= 0.0 || std::abs(rate) >= options_.min_pan_rate_rad_per_s;
    if (active_) {
        Active& a = *active_;
        const double step = centre_rad - a.last_centre_rad;
        if (a.info.pan_direction == 0 && step != 0.0) a.info.pan_direction = step > 0.0 ? 1 : -1;
        if (a.info.pan_direction * step < 0.0) {
            fault(IncompleteReason::pan_reversed, "centre pan " + format_rad(centre_rad) + " after " +
                                                      format_rad(a.last_centre_rad) + " (direction " +
                                                      std::to_string(a.info.pan_direction) + ")");
        } else if (!moving) {
            if (!a.stall_since_ns) a.stall_since_ns = pan.centre_ns;
            else if (static_cast<double>(pan.centre_ns - *a.stall_since_ns) * 1e-9 > options_.max_pan_stall_s)
                fault(IncompleteReason::pan_stopped,
                      "pan rate " + format_rad(rate) + "/s for " +
                          std::to_string(static_cast<double>(pan.centre_ns - *a.stall_since_ns) * 1e-9) + " s");
        } else {
            a.stall_since_ns.reset();
        }
    }
    if (!active_ && moving) start_sweep(scan, tilt, centre_rad, rate);

    // ---- halves and the end of the sweep (calib::separate's rule on the centre ray) ----
    if (!active_) return;
    const double travel = std::abs(centre_rad - active_->start_centre_rad);
    if (travel >= kFullTurnRad) {
        finish_sweep();
        start_sweep(scan, tilt, centre_rad, rate);
    } else if (active_->info.scan_count >= options_.max_sweep_scans) {
        fault(IncompleteReason::too_long, std::to_string(active_->info.scan_count) + " scans for " +
                                              format_rad(travel) + " of pan travel (max_sweep_scans " +
                                              std::to_string(options_.max_sweep_scans) + ")");
        start_sweep(scan, tilt, centre_rad, rate);
    } else if (travel >= kHalfTurnRad && active_->half == SweepHalf::front) {
        finish_half(true, {});
        active_->half = SweepHalf::followed;
        if (options_.publish_half_sweeps) active_->half_frame = new_half_frame(last_half_points_ + last_half_points_ / 16);
    }
}

std::size_t CapturePipeline::place_rays(const utm30lx::Scan& scan, const PanCurve& curve, double tilt_rad,
                                        std::size_t& values) {
    const calib::ScanGeometry& g = *scan.geometry;
    const Eigen::Index steps = g.step_count();
    const std::int32_t first_step = g.first_step();
    const double latency_s = corrector_->installation().latency_s;
    for (Eigen::Index k = 0; k < steps; ++k) {
        const std::int64_t t =
            scan.host_step0_ns + static_cast<std::int64_t>((first_step + static_cast<std::int32_t>(k)) * scan.step_period_ns + 0.5);
        time_ns_[k] = t;
        const double dt = curve.seconds_from_middle(t);
        pan_reported_rad_[k] = curve.unwrapped_rad(dt);
        pan_true_rad_[k] = curve.unwrapped_rad(dt - latency_s);
        pan_sigma_rad_[k] = curve.sigma_rad(dt);
    }
    range_m_.setConstant(kNaN);
    intensity_.setZero();
    const double dmin = g.pp().dmin_mm, dmax = g.pp().dmax_mm;
    // A partial last cluster (cluster > 1) may centre beyond the geometry's last step: it has no
    // slot on the step grid and is dropped like an invalid reading.
    const std::size_t sent = scan.ranges_mm.size();
    const Eigen::Index first_centre = scan.start_step - first_step + (scan.cluster - 1) / 2;
    const std::size_t placeable =
        first_centre >= steps ? 0 : static_cast<std::size_t>((steps - 1 - first_centre) / scan.cluster + 1);
    values = std::min(sent, placeable);
    const bool with_intensity = !scan.intensities.empty();
    std::size_t valid = 0;
    for (std::size_t i = 0; i < values; ++i) {
        const Eigen::Index k = grid_index(scan, i, first_step);
        const auto mm = static_cast<double>(scan.ranges_mm[i]);
        if (with_intensity) intensity_[k] = static_cast<std::uint16_t>(std::min<std::uint32_t>(scan.intensities[i], 0xffff));
        // Values below DMIN are the UTM-30LX's error codes (1..5) or unusable (SCIP reference §5.2).
        if (mm >= dmin && mm <= dmax) {
            range_m_[k] = mm / 1000.0;  // as calib and the simulator convert (bit-identical sweeps)
            ++valid;
        }
    }
    counters_.rays_valid += valid;
    counters_.rays_invalid += sent - valid;
    corrector_->correct_scan(range_m_, pan_true_rad_, tilt_rad, points_m_);
    return valid;
}

std::shared_ptr<CloudFrame> CapturePipeline::scan_frame(const utm30lx::Scan& scan, const ScanTilt& tilt,
                                                        std::size_t valid, std::size_t values) const {
    const std::int32_t first_step = scan.geometry->first_step();
    const std::int64_t first_ray_ns = scan.ray_host_ns(0);
    const double latency_ns = corrector_->installation().latency_s * 1e9;
    const std::int64_t stamp_ns = first_ray_ns - static_cast<std::int64_t>(std::llround(latency_ns));
    auto frame = std::make_shared<CloudFrame>();
    frame->kind = CloudKind::scan;
    frame->sweep_id = active_ ? active_->info.id : 0;
    frame->half = active_ ? active_->half : SweepHalf::front;
    frame->stamp_ns = stamp_ns;
    frame->stamp_unix_ns = stamp_ns + options_.unix_offset_ns;
    frame->received_ns = scan.host_receive_ns;
    frame->first_scan = frame->last_scan = scan.seq;
    frame->calibration_version = applied_version_;
    frame->tilt_rad = tilt.tilt_rad;
    frame->tilt_source = tilt.source;
    frame->points.resize(valid);
    const auto seq32 = static_cast<std::uint32_t>(scan.seq);
    std::size_t j = 0;
    for (std::size_t i = 0; i < values; ++i) {
        const Eigen::Index k = grid_index(scan, i, first_step);
        if (!(range_m_[k] == range_m_[k])) continue;
        CloudPoint& p = frame->points[j++];
        p.x_m = static_cast<float>(points_m_(0, k));
        p.y_m = static_cast<float>(points_m_(1, k));
        p.z_m = static_cast<float>(points_m_(2, k));
        p.intensity = static_cast<float>(intensity_[k]);
        p.t_s = static_cast<float>(static_cast<double>(time_ns_[k] - first_ray_ns) * 1e-9);
        p.scan = seq32;
        p.beam = static_cast<std::uint16_t>(k + first_step);
    }
    return frame;
}

void CapturePipeline::add_to_sweep(const utm30lx::Scan& scan, double tilt_rad, double centre_rad,
                                   const CloudFrame& frame) {
    Active& a = *active_;
    a.last_centre_rad = centre_rad;
    a.info.last_seq = scan.seq;
    ++a.info.scan_count;
    a.info.pan_travel_rad = std::abs(centre_rad - a.start_centre_rad);
    a.info.end_ns = time_ns_[scan.geometry->step_count() - 1];
    a.info.calibration_version_last = applied_version_;
    if (a.half_frame) {
        CloudFrame& h = *a.half_frame;
        if (a.half_scans == 0) {
            h.kind = CloudKind::half_sweep;
            h.sweep_id = a.info.id;
            h.half = a.half;
            h.stamp_ns = frame.stamp_ns;
            h.stamp_unix_ns = frame.stamp_unix_ns;
            h.first_scan = scan.seq;
            h.calibration_version = applied_version_;
            h.tilt_rad = a.tilt_rad;
            h.tilt_source = a.tilt_source;
        }
        h.last_scan = scan.seq;
        if (h.calibration_version != applied_version_) h.calibration_changed = true;
        const auto offset_s = static_cast<double>(frame.stamp_ns - h.stamp_ns) * 1e-9;
        const std::size_t old = h.points.size();
        h.points.insert(h.points.end(), frame.points.begin(), frame.points.end());
        for (std::size_t i = old; i < h.points.size(); ++i)
            h.points[i].t_s = static_cast<float>(offset_s + static_cast<double>(h.points[i].t_s));
        ++a.half_scans;
    }
    if (a.sweep) append_to_sweep(scan, tilt_rad);
}

void CapturePipeline::on_scan(const utm30lx::Scan& scan, const PanAt& pan_at, const ScanTilt& tilt) {
    ++counters_.scans_in;
    if (auto valid = validate(scan); !valid) {
        ++counters_.scans_rejected;
        fault(IncompleteReason::bad_scan, valid.error().message);
        return;
    }
    check_continuity(scan);
    if (active_ && !same_geometry(*scan.geometry, active_->geometry))
        fault(IncompleteReason::geometry_changed, "scan " + std::to_string(scan.seq) + " has another scan geometry");
    check_tilt(tilt);
    if (!tilt.known) {
        ++counters_.scans_tilt_unknown;
        return;
    }
    ensure_corrector(scan.geometry);
    // The pan over the scan: three model evaluations spanning the whole step grid.
    const std::optional<ScanPan> pan = scan_pan(scan, pan_at);
    if (!pan) return;
    follow_pan(scan, tilt, *pan);
    std::size_t values = 0;
    const std::size_t valid = place_rays(scan, pan->curve, tilt.tilt_rad, values);
    const std::shared_ptr<CloudFrame> frame = scan_frame(scan, tilt, valid, values);
    ++counters_.scans_published;
    if (!active_) ++counters_.scans_idle;
    if (!tilt.at_rest) ++counters_.scans_tilt_moving;
    if (sinks_.on_scan_frame) sinks_.on_scan_frame(frame);
    if (active_) add_to_sweep(scan, tilt.tilt_rad, pan->centre.unwrapped_rad, *frame);
}

void CapturePipeline::check_tilt(const ScanTilt& tilt) {
    if (!active_) return;
    if (!tilt.known) {
        fault(IncompleteReason::tilt_changed, "the tilt moves and no reading places it");
        return;
    }
    if (tilt.at_rest && tilt.tilt_rad == active_->tilt_rad) return;
    active_->info.tilts_rad.push_back(tilt.tilt_rad);
    fault(IncompleteReason::tilt_changed, std::string(tilt.at_rest ? "tilt " : "the tilt moves: ") +
                                              format_rad(tilt.tilt_rad) + " at the scan, the sweep's " +
                                              format_rad(active_->tilt_rad));
}

}  // namespace r2d::daemon
