#include "r2d/sim/scene.hpp"

#include "r2d/common/units.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace r2d::sim {

namespace {
constexpr double kEpsilon = 1e-12;
}  // namespace

Pose Pose::from_rpy_deg(const Eigen::Vector3d& position_m, const Eigen::Vector3d& rpy_deg) {
    const Eigen::Vector3d r = rpy_deg * units::kRadPerDeg;
    Pose p;
    p.position_m = position_m;
    p.orientation = Eigen::AngleAxisd(r.z(), Eigen::Vector3d::UnitZ()) *
                    Eigen::AngleAxisd(r.y(), Eigen::Vector3d::UnitY()) *
                    Eigen::AngleAxisd(r.x(), Eigen::Vector3d::UnitX());
    return p;
}

Scene::Scene(const Room& room, std::vector<Box> boxes) : room_(room), boxes_(std::move(boxes)) {
    const auto& lo = room_.min_xy_m;
    const auto& hi = room_.max_xy_m;
    planes_.push_back({Eigen::Vector3d::UnitZ(), 0.0, SurfaceKind::floor, 0, room_.floor_reflectivity});
    // The ceiling is the plane z = h through the room centre, rotated about the tilt axis; its
    // normal points down into the room.
    const Eigen::Vector3d centre((lo.x() + hi.x()) / 2, (lo.y() + hi.y()) / 2, room_.height_m);
    const double axis_rad = units::deg_to_rad(room_.ceiling_tilt_axis_deg);
    const Eigen::Vector3d axis(std::cos(axis_rad), std::sin(axis_rad), 0.0);
    const Eigen::Vector3d down =
        Eigen::AngleAxisd(units::deg_to_rad(room_.ceiling_tilt_deg), axis) * -Eigen::Vector3d::UnitZ();
    planes_.push_back({down, down.dot(centre), SurfaceKind::ceiling, 0, room_.ceiling_reflectivity});
    planes_.push_back({Eigen::Vector3d::UnitX(), lo.x(), SurfaceKind::wall, 0, room_.wall_reflectivity});
    planes_.push_back({-Eigen::Vector3d::UnitX(), -hi.x(), SurfaceKind::wall, 1, room_.wall_reflectivity});
    planes_.push_back({Eigen::Vector3d::UnitY(), lo.y(), SurfaceKind::wall, 2, room_.wall_reflectivity});
    planes_.push_back({-Eigen::Vector3d::UnitY(), -hi.y(), SurfaceKind::wall, 3, room_.wall_reflectivity});
}

bool Scene::contains(const Eigen::Vector3d& p) const {
    for (const Plane& pl : planes_)
        if (pl.normal.dot(p) < pl.offset_m) return false;
    for (const Box& b : boxes_)
        if ((p.array() > b.min_m.array()).all() && (p.array() < b.max_m.array()).all()) return false;
    return true;
}

std::optional<Hit> Scene::cast(const Eigen::Vector3d& origin, const Eigen::Vector3d& direction) const {
    const double norm = direction.norm();
    if (norm < kEpsilon) return std::nullopt;
    const Eigen::Vector3d dir = direction / norm;

    double best_t = std::numeric_limits<double>::infinity();
    Hit best;

    // The room is the intersection of half-spaces: from inside, the ray leaves it through the
    // nearest plane it moves away from. From outside, it enters through the farthest entering
    // plane, provided that point precedes every exit.
    double t_enter = 0.0;
    double t_exit = std::numeric_limits<double>::infinity();
    const Plane* enter_plane = nullptr;
    const Plane* exit_plane = nullptr;
    for (const Plane& pl : planes_) {
        const double along = pl.normal.dot(dir);
        const double dist = pl.normal.dot(origin) - pl.offset_m;  // >= 0 inside
        if (std::abs(along) < kEpsilon) {
            if (dist < 0) {
                t_exit = -1;  // parallel and outside: the ray never enters
            }
            continue;
        }
        const double t = -dist / along;
        if (along < 0) {
            if (t < t_exit) {
                t_exit = t;
                exit_plane = &pl;
            }
        } else if (t > t_enter) {
            t_enter = t;
            enter_plane = &pl;
        }
    }
    const auto record = [&](double t, const Eigen::Vector3d& normal, double refl, SurfaceKind kind,
                            int index) {
        if (t <= kEpsilon || t >= best_t) return;
        best_t = t;
        best.range_m = t;
        best.incidence_rad = std::acos(std::clamp(std::abs(normal.dot(dir)), 0.0, 1.0));
        best.reflectivity = refl;
        best.kind = kind;
        best.index = index;
    };
    if (t_enter <= t_exit && t_exit > 0) {
        if (enter_plane == nullptr) {
            if (exit_plane)
                record(t_exit, exit_plane->normal, exit_plane->reflectivity, exit_plane->kind,
                       exit_plane->index);
        } else {
            record(t_enter, enter_plane->normal, enter_plane->reflectivity, enter_plane->kind,
                   enter_plane->index);
        }
    }

    // Boxes: slab test, the entry face is the hit (rays starting inside a box are ignored).
    for (std::size_t i = 0; i < boxes_.size(); ++i) {
        const Box& b = boxes_[i];
        double t0 = -std::numeric_limits<double>::infinity();
        double t1 = std::numeric_limits<double>::infinity();
        int face_axis = -1;
        double face_sign = 0;
        bool miss = false;
        for (int a = 0; a < 3; ++a) {
            if (std::abs(dir[a]) < kEpsilon) {
                if (origin[a] <= b.min_m[a] || origin[a] >= b.max_m[a]) miss = true;
                continue;
            }
            double ta = (b.min_m[a] - origin[a]) / dir[a];
            double tb = (b.max_m[a] - origin[a]) / dir[a];
            double sign = -1;  // entering through the min face: outward normal -axis
            if (ta > tb) {
                std::swap(ta, tb);
                sign = 1;
            }
            if (ta > t0) {
                t0 = ta;
                face_axis = a;
                face_sign = sign;
            }
            t1 = std::min(t1, tb);
        }
        if (miss || face_axis < 0 || t0 > t1 || t0 <= 0) continue;
        Eigen::Vector3d normal = Eigen::Vector3d::Zero();
        normal[face_axis] = face_sign;
        record(t0, normal, b.reflectivity, SurfaceKind::box, static_cast<int>(i));
    }

    if (!std::isfinite(best_t)) return std::nullopt;
    return best;
}

double Noise::uniform01() { return static_cast<double>(rng_() >> 11) * 0x1.0p-53; }

double Noise::gaussian() {
    if (has_spare_) {
        has_spare_ = false;
        return spare_;
    }
    double u1 = uniform01();
    while (u1 <= 0.0) u1 = uniform01();
    const double u2 = uniform01();
    const double radius = std::sqrt(-2.0 * std::log(u1));
    const double angle = 2.0 * units::kPi * u2;
    spare_ = radius * std::sin(angle);
    has_spare_ = true;
    return radius * std::cos(angle);
}

Measurement measure(const std::optional<Hit>& hit, const RangeModel& model, Noise& noise) {
    Measurement m;
    m.intensity = model.intensity_min;
    if (!hit || hit->reflectivity <= 0.0 || hit->range_m > model.max_range_m) {
        m.range_mm = kNoObjectCode;
        return m;
    }
    m.truth_range_m = hit->range_m - model.range_offset_m;
    const double noisy_mm = *m.truth_range_m * 1000.0 + model.sigma_mm * noise.gaussian();
    const double rounded_mm = std::round(noisy_mm);
    if (rounded_mm < static_cast<double>(model.dmin_mm)) {
        m.range_mm = kTooNearCode;
        return m;
    }
    if (rounded_mm > static_cast<double>(model.dmax_mm) || rounded_mm > model.max_range_m * 1000.0) {
        m.range_mm = kNoObjectCode;
        return m;
    }
    m.range_mm = static_cast<std::uint32_t>(rounded_mm);
    const double r = std::max(hit->range_m, model.intensity_near_m);
    const double raw = model.intensity_gain * hit->reflectivity * std::cos(hit->incidence_rad) / (r * r);
    m.intensity = static_cast<std::uint32_t>(std::clamp(
        std::round(raw), static_cast<double>(model.intensity_min), static_cast<double>(model.intensity_max)));
    return m;
}

}  // namespace r2d::sim
