// The simulated world: a room (floor, ceiling, four walls) with boxes in it, ray casting against
// it, the sensor pose over time, and the UTM-30LX range/intensity model. Pure: no I/O, no clock.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>

#include <cstdint>
#include <optional>
#include <random>
#include <vector>

namespace r2d::sim {

/// Sensor pose in the world frame (z up): position and orientation of the sensor frame.
struct Pose {
    Eigen::Vector3d position_m = Eigen::Vector3d::Zero();
    Eigen::Quaterniond orientation = Eigen::Quaterniond::Identity();

    /// Orientation from roll (about x), pitch (about y), yaw (about z) in degrees, applied as
    /// R = Rz(yaw) * Ry(pitch) * Rx(roll).
    [[nodiscard]] static Pose from_rpy_deg(const Eigen::Vector3d& position_m,
                                           const Eigen::Vector3d& rpy_deg);
};

/// Where the sensor is at a given simulated instant. Each beam is fired from the pose at its own
/// firing time, so a moving mount (a pan-tilt unit) plugs in here.
class PoseSource {
public:
    virtual ~PoseSource() = default;
    /// Pose at simulated time `t_ns`. Called with non-decreasing times within one scan.
    [[nodiscard]] virtual Pose pose_at(std::int64_t t_ns) = 0;
};

/// A sensor that does not move.
class StaticPose final : public PoseSource {
public:
    explicit StaticPose(const Pose& pose) : pose_(pose) {}
    [[nodiscard]] Pose pose_at(std::int64_t /*t_ns*/) override { return pose_; }
    void set(const Pose& pose) { pose_ = pose; }

private:
    Pose pose_;
};

enum class SurfaceKind : std::uint8_t { floor, ceiling, wall, box };

/// An axis-aligned box standing in the room.
struct Box {
    Eigen::Vector3d min_m = Eigen::Vector3d::Zero();
    Eigen::Vector3d max_m = Eigen::Vector3d::Ones();
    double reflectivity = 0.5;  ///< 0..1; 0 gives no return
};

/// The room: floor z = 0, walls at x = min/max and y = min/max, ceiling at `height_m` above the
/// room centre, optionally tilted by `ceiling_tilt_deg` about a horizontal axis through the
/// centre whose direction is `ceiling_tilt_axis_deg` from +x.
struct Room {
    Eigen::Vector2d min_xy_m{-3.0, -4.0};
    Eigen::Vector2d max_xy_m{3.0, 4.0};
    double height_m = 3.0;
    double ceiling_tilt_deg = 0.0;
    double ceiling_tilt_axis_deg = 0.0;
    double floor_reflectivity = 0.3;
    double ceiling_reflectivity = 0.8;
    double wall_reflectivity = 0.6;
};

/// The nearest surface along a ray.
struct Hit {
    double range_m = 0.0;        ///< distance from the ray origin
    double incidence_rad = 0.0;  ///< angle between the ray and the surface normal, 0..pi/2
    double reflectivity = 0.0;
    SurfaceKind kind = SurfaceKind::wall;
    int index = 0;  ///< wall 0..3 (x-min, x-max, y-min, y-max) or box index
};

/// One plane of the room: inside when normal·p >= offset_m.
struct RoomSurface {
    Eigen::Vector3d normal;  ///< unit, pointing into the room
    double offset_m = 0.0;
    SurfaceKind kind = SurfaceKind::wall;
    int index = 0;           ///< wall 0..3 (x-min, x-max, y-min, y-max); 0 for floor and ceiling
    double reflectivity = 0.0;
};

class Scene {
public:
    Scene(const Room& room, std::vector<Box> boxes);

    /// Nearest hit of the ray origin + t*direction, t > 0 (`direction` need not be unit
    /// length). Rays from inside the room always hit something; nullopt only for origins
    /// outside it that miss everything.
    [[nodiscard]] std::optional<Hit> cast(const Eigen::Vector3d& origin_m,
                                          const Eigen::Vector3d& direction) const;

    /// True when `p` is inside the room and outside every box.
    [[nodiscard]] bool contains(const Eigen::Vector3d& p_m) const;

    [[nodiscard]] const Room& room() const noexcept { return room_; }
    [[nodiscard]] const std::vector<Box>& boxes() const noexcept { return boxes_; }
    /// The room's six planes: floor, ceiling (tilted as configured), then the walls.
    [[nodiscard]] const std::vector<RoomSurface>& surfaces() const noexcept { return planes_; }

private:
    using Plane = RoomSurface;
    Room room_;
    std::vector<Box> boxes_;
    std::vector<Plane> planes_;
};

/// The sensor's measurement model.
struct RangeModel {
    double sigma_mm = 10.0;       ///< Gaussian range noise
    double max_range_m = 30.0;    ///< beyond this: error code 1 (no object in range)
    double intensity_gain = 10000.0;  ///< I = gain * reflectivity * cos(incidence) / r^2
    double intensity_near_m = 0.2;    ///< r is floored here so near returns saturate
    std::uint32_t intensity_min = 100;
    std::uint32_t intensity_max = 16000;
    std::uint32_t dmin_mm = 23;   ///< below: error code 4 (out of range at the near end)
    std::uint32_t dmax_mm = 60000;
    /// δρ: the sensor reads the true distance minus this (calibration.md §2.2: ρ' = ρ + δρ).
    double range_offset_m = 0.0;
};

/// UTM-30LX distance error codes used by the model (reference §5.2).
inline constexpr std::uint32_t kNoObjectCode = 1;  ///< no return, or beyond max range / DMAX
inline constexpr std::uint32_t kTooNearCode = 4;   ///< object nearer than DMIN

/// One beam's result.
struct Measurement {
    std::uint32_t range_mm = kNoObjectCode;  ///< distance, or an error code 1..5
    std::uint32_t intensity = 0;
    /// The noiseless reading (distance − range offset); nullopt when there is no return.
    std::optional<double> truth_range_m;
};

/// Gaussian noise source with a fixed algorithm (Box-Muller over mt19937_64) so that the same
/// seed gives the same numbers with every standard library.
class Noise {
public:
    explicit Noise(std::uint64_t seed) : rng_(seed) {}
    [[nodiscard]] double uniform01();       ///< [0, 1)
    [[nodiscard]] double gaussian();        ///< N(0, 1)
    [[nodiscard]] std::uint64_t bits() { return rng_(); }
    void reseed(std::uint64_t seed) {
        rng_.seed(seed);
        has_spare_ = false;
    }

private:
    std::mt19937_64 rng_;
    bool has_spare_ = false;
    double spare_ = 0.0;
};

/// Applies the range model to a ray-cast result: the range offset, noise, 1 mm quantisation, error codes for no
/// return (1), beyond max range or DMAX (1) and nearer than DMIN (4), and an intensity that
/// falls with range and incidence, clamped to [intensity_min, intensity_max]. Error-coded
/// values carry intensity_min.
[[nodiscard]] Measurement measure(const std::optional<Hit>& hit, const RangeModel& model,
                                  Noise& noise);

}  // namespace r2d::sim
