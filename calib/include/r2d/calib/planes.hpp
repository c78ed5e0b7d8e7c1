// Planes of a room cloud: total-least-squares fits and a segmentation of a rig's cloud into the
// ceiling, the floor, the walls and other planar patches. The joint stage fits its parameters on
// these planes; the quality metrics measure deviation from them. No I/O.
#pragma once

#include <Eigen/Core>

#include <cstdint>
#include <span>
#include <string_view>
#include <vector>

namespace r2d::calib {

enum class PlaneKind : std::uint8_t {
    ceiling,  ///< normal within a few degrees of the pan axis, above the rig
    floor,    ///< the same, below the rig
    wall,     ///< normal within a few degrees of horizontal
    other,    ///< any other planar patch (a box side, a slope)
};
[[nodiscard]] std::string_view to_string(PlaneKind k) noexcept;

/// A plane n·p = offset_m (n unit), in the frame of the points it was fitted to.
struct FittedPlane {
    Eigen::Vector3d normal = Eigen::Vector3d::UnitZ();
    double offset_m = 0.0;
    int points = 0;
    double rms_m = 0.0;          ///< RMS of the point-to-plane distances of its members
    PlaneKind kind = PlaneKind::other;

    [[nodiscard]] double distance_m(const Eigen::Vector3d& p) const noexcept { return normal.dot(p) - offset_m; }
};

/// A plane and the cloud columns that belong to it.
struct PlaneSegment {
    FittedPlane plane;
    std::vector<Eigen::Index> members;
};

/// Total-least-squares plane through `members` of `points_m` (all columns when empty): the
/// normal is the eigenvector of the smallest eigenvalue of the scatter, oriented toward the
/// origin of the frame (the rig) so n·p − d < 0 behind the surface. Fewer than 3 points or
/// collinear points give points = 0.
[[nodiscard]] FittedPlane fit_plane(const Eigen::Ref<const Eigen::Matrix3Xd>& points_m,
                                    std::span<const Eigen::Index> members = {});

struct SegmentOptions {
    /// Points farther than this from a candidate plane do not join it (also the robust gate of
    /// the refit). Must cover the noise: ≥ 3σ of the range noise plus the calibration error.
    double inlier_distance_m = 0.06;
    int min_points = 2000;            ///< smaller patches are not reported
    double horizontal_tolerance_deg = 10.0;  ///< ceiling/floor: normal within this of the pan axis
    double vertical_tolerance_deg = 10.0;    ///< wall: normal within this of horizontal
    int max_planes = 12;
    std::uint64_t seed = 1;           ///< for any random sampling (deterministic for a seed)
    /// Leave out points within inlier_distance_m of two planes (along the room's edges and
    /// corners), whose membership the noise decides: an estimator fitting to the planes would
    /// see their misassignment as a bias.
    bool exclude_ambiguous = false;
};

/// Segments the valid columns of `points_m` (finite) into planes, largest first, each refitted
/// on its inliers and classified. Points belong to at most one plane.
[[nodiscard]] std::vector<PlaneSegment> segment_planes(const Eigen::Ref<const Eigen::Matrix3Xd>& points_m,
                                                       const SegmentOptions& options = {});

}  // namespace r2d::calib
