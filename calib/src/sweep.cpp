#include "r2d/calib/sweep.hpp"

#include <cmath>
#include <limits>
#include <numbers>

namespace r2d::calib {

bool Sweep::valid(Eigen::Index k) const noexcept {
    const double r = range_m[k];
    return std::isfinite(r) && r > 0.0 && std::isfinite(time_s[k]) && std::isfinite(pan_rad[k]);
}

void Sweep::resize(Eigen::Index scan_count) {
    scans.assign(static_cast<std::size_t>(scan_count), SweepScan{});
    const Eigen::Index n = scan_count * steps_per_scan();
    range_m = Eigen::ArrayXd::Constant(n, std::numeric_limits<double>::quiet_NaN());
    intensity = Eigen::Array<std::uint16_t, Eigen::Dynamic, 1>::Zero(n);
    time_s = Eigen::ArrayXd::Zero(n);
    pan_rad = Eigen::ArrayXd::Zero(n);
    pan_sigma_rad = Eigen::ArrayXd::Zero(n);
    tilt_rad = Eigen::ArrayXd::Zero(n);
}

void Sweep::append(const Sweep& other) {
    const Eigen::Index old = ray_count();
    const Eigen::Index add = other.ray_count();
    scans.insert(scans.end(), other.scans.begin(), other.scans.end());
    scan_times_settled = scan_times_settled && other.scan_times_settled;
    const auto grow = [&](auto& mine, const auto& theirs) {
        mine.conservativeResize(old + add);
        mine.segment(old, add) = theirs;
    };
    grow(range_m, other.range_m);
    grow(intensity, other.intensity);
    grow(time_s, other.time_s);
    grow(pan_rad, other.pan_rad);
    grow(pan_sigma_rad, other.pan_sigma_rad);
    grow(tilt_rad, other.tilt_rad);
}

Result<> Sweep::check() const {
    if (auto violation = first_violation()) return r2d::fail(std::move(*violation));
    return {};
}

std::optional<std::string> Sweep::first_violation() const {
    const Eigen::Index n = ray_count();
    const auto size_ok = [&](Eigen::Index size, const char* name) -> std::optional<std::string> {
        if (size != n)
            return std::string(name) + ": " + std::to_string(size) + " values for " + std::to_string(n) +
                   " rays (" + std::to_string(scan_count()) + " scans of " + std::to_string(steps_per_scan()) +
                   " steps)";
        return std::nullopt;
    };
    for (auto e : {size_ok(range_m.size(), "range_m"), size_ok(intensity.size(), "intensity"),
                   size_ok(time_s.size(), "time_s"), size_ok(pan_rad.size(), "pan_rad"),
                   size_ok(pan_sigma_rad.size(), "pan_sigma_rad"), size_ok(tilt_rad.size(), "tilt_rad")})
        if (e) return e;
    const auto at = [&](const char* name, Eigen::Index k, const char* what) {
        return std::string(name) + " of ray " + std::to_string(k) + " (scan " +
               std::to_string(k / steps_per_scan()) + ", step " +
               std::to_string(geometry.first_step() + k % steps_per_scan()) + ") " + what;
    };
    for (std::size_t s = 0; s < scans.size(); ++s)
        if (!std::isfinite(scans[s].stamp_s)) return "stamp_s of scan " + std::to_string(s) + " is not finite";
    for (Eigen::Index k = 0; k < n; ++k) {
        if (!std::isfinite(time_s[k])) return at("time_s", k, "is not finite");
        if (!std::isfinite(pan_rad[k])) return at("pan_rad", k, "is not finite");
        if (!std::isfinite(tilt_rad[k])) return at("tilt_rad", k, "is not finite");
        if (!std::isfinite(pan_sigma_rad[k]) || pan_sigma_rad[k] < 0.0)
            return at("pan_sigma_rad", k, "is not a finite value >= 0");
        const double r = range_m[k];
        if (!std::isnan(r) && (!std::isfinite(r) || r <= 0.0)) return at("range_m", k, "is neither NaN nor finite > 0");
    }
    // Monotonic by centre rays, scan to scan: encoder quantisation and pan noise may jitter
    // single rays, but a sweep pans one way.
    int direction = 0;
    const std::int32_t centre = geometry.pp().afrt;
    for (Eigen::Index s = 1; s < scan_count(); ++s) {
        const double a = pan_rad[index(s - 1, centre)], b = pan_rad[index(s, centre)];
        if (a == b) continue;
        const int d = b > a ? 1 : -1;
        if (direction == 0) direction = d;
        else if (d != direction) return at("pan_rad", index(s, centre), "reverses the pan direction (a sweep pans one way)");
    }
    return std::nullopt;
}

SweepHalves separate(const Sweep& sweep) {
    SweepHalves halves;
    if (sweep.scans.empty()) return halves;
    const std::int32_t centre = sweep.geometry.pp().afrt;
    const double start = sweep.pan_rad[sweep.index(0, centre)];
    const double half = std::numbers::pi;
    for (Eigen::Index s = 0; s < sweep.scan_count(); ++s) {
        const double travel = std::abs(sweep.pan_rad[sweep.index(s, centre)] - start);
        halves.travel_rad = std::max(halves.travel_rad, travel);
        if (travel < half) halves.front.push_back(s);
        else if (travel < 2.0 * half) halves.followed.push_back(s);
    }
    return halves;
}

Eigen::ArrayXd Sweep::pan_rate_rad_per_s() const {
    const Eigen::Index n = ray_count();
    Eigen::ArrayXd rate = Eigen::ArrayXd::Zero(n);
    if (scan_count() < 2) return rate;
    // One rate per scan from its neighbours' centre rays (a ray's own pan sample is jittered by
    // quantisation; the motion over 50 ms is what the latency derivative needs).
    const std::int32_t centre = geometry.pp().afrt;
    const Eigen::Index steps = steps_per_scan();
    for (Eigen::Index s = 0; s < scan_count(); ++s) {
        const Eigen::Index a = std::max<Eigen::Index>(s - 1, 0), b = std::min<Eigen::Index>(s + 1, scan_count() - 1);
        const double dt = time_s[index(b, centre)] - time_s[index(a, centre)];
        const double w = dt != 0.0 ? (pan_rad[index(b, centre)] - pan_rad[index(a, centre)]) / dt : 0.0;
        rate.segment(s * steps, steps) = w;
    }
    return rate;
}

std::vector<Eigen::Index> all_scans(const Sweep& sweep) {
    std::vector<Eigen::Index> out(static_cast<std::size_t>(sweep.scan_count()));
    for (Eigen::Index s = 0; s < sweep.scan_count(); ++s) out[static_cast<std::size_t>(s)] = s;
    return out;
}

}  // namespace r2d::calib
