// A corrected point cloud as the capture pipeline publishes it and the control server streams it:
// one scan, or one half sweep (scan_front: the first 180° of a 360° pan, scan_followed: the next
// 180°). Frames are immutable once published and shared between every client queue, so a frame
// costs one allocation however many clients watch it.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

namespace r2d::daemon {

/// One corrected ray. Coordinates are in the pan frame ("r2d_pan": origin on the pan axis, z up
/// along it, x at pan zero; calib/rig_model.hpp's P), in metres.
struct CloudPoint {
    float x_m = 0.0F;
    float y_m = 0.0F;
    float z_m = 0.0F;
    float intensity = 0.0F;   ///< the sensor's intensity value (ME), 0 with MD
    float t_s = 0.0F;         ///< firing time of the ray minus the frame's stamp_ns, seconds
    std::uint32_t scan = 0;   ///< the scan's sequence number (utm30lx::Scan::seq, low 32 bits)
    std::uint16_t beam = 0;   ///< the sensor step (0..1080 on the UTM-30LX; 540 is the centreline)
};

/// Which cloud a frame carries.
enum class CloudKind : std::uint8_t {
    scan,        ///< the rays of one scan
    half_sweep,  ///< the scans of one half of a 360° sweep
};

/// The half of a 360° sweep (the paper's Algorithm 1, Separate).
enum class SweepHalf : std::uint8_t {
    front,     ///< scan_front: the first 180° of pan travel
    followed,  ///< scan_followed: the second 180°
};

/// Where a frame's tilt came from.
enum class TiltSource : std::uint8_t {
    commanded,  ///< the position the PTU was commanded to and reached
    measured,   ///< the PTU's tilt model at the scan (while it moved, or where it was moved to)
};

struct CloudFrame {
    CloudKind kind = CloudKind::scan;
    std::uint64_t sweep_id = 0;        ///< the sweep the scan or half belongs to (from 1; 0: none)
    SweepHalf half = SweepHalf::front; ///< the half the scan or half sweep belongs to
    /// False when a fault (lost scans, no pan estimate, a reconnect, a mode change) interrupted
    /// the half sweep: it is published for what it is, never as whole. Always true for a scan.
    bool complete = true;
    std::string incomplete_reason;     ///< why not complete ("" when complete)
    std::int64_t stamp_ns = 0;         ///< host CLOCK_MONOTONIC time of the first ray, ns
    std::int64_t stamp_unix_ns = 0;    ///< the same instant on the system clock (UTC), ns
    /// Scan frames: host CLOCK_MONOTONIC time at which the read that completed the scan's data
    /// block returned (utm30lx::Scan::host_receive_ns), ns; 0 for half sweeps (not sent).
    std::int64_t received_ns = 0;
    std::uint64_t first_scan = 0;      ///< sequence numbers of the first and last scan included
    std::uint64_t last_scan = 0;
    std::uint64_t calibration_version = 0;  ///< increases whenever the applied correction changes
    /// Half sweep: the correction changed within it; calibration_version is its first scan's.
    bool calibration_changed = false;
    /// The tilt the points were placed with (a half sweep has one), radians, and its source.
    double tilt_rad = 0.0;
    TiltSource tilt_source = TiltSource::commanded;
    std::vector<CloudPoint> points;    ///< rays without a valid return are left out
};

using CloudFramePtr = std::shared_ptr<const CloudFrame>;

}  // namespace r2d::daemon
