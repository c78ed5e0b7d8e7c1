// r2dlidard's capture pipeline (issue 5 item 3): each UTM-30LX scan joined with the PTU's pan
// model at every ray's host time, deskewed ray by ray, corrected with the current installation and
// published as a scan frame; scans assembled into half-sweep frames (scan_front, scan_followed) and
// into the raw calib::Sweep of every 360° pan that the online bias stage, the full calibration
// and the recorder consume. Faults (lost scans, a reconnect, no pan, the pan stopping or
// reversing, a tilt or geometry change, a mode change) mark the sweep in progress incomplete.
//
// Pure logic: no Asio, no sockets, no clock, no threads. It runs on the daemon's io thread and is
// called from the UTM-30LX driver's scan sink; a scan costs a few pan-model evaluations, one
// correction pass and the frame's allocation (the per-ray work reuses buffers).
//
// SweepRecorder (bottom) writes complete sweeps to sweep files; that is file I/O of ~33 MB per
// sweep and belongs on the daemon's worker thread, never on the io thread.
#pragma once

#include "r2d/calib/correction.hpp"
#include "r2d/calib/rig_model.hpp"
#include "r2d/calib/scan_geometry.hpp"
#include "r2d/calib/sweep.hpp"
#include "r2d/common/result.hpp"
#include "r2d/daemon/cloud.hpp"
#include "r2d/ptu_d48e/pan_model.hpp"
#include "r2d/ptu_d48e/tilt_model.hpp"
#include "r2d/utm30lx/driver.hpp"

#include <Eigen/Core>

#include <array>
#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace r2d::daemon {

/// The PTU driver's pan_at: the pan model's answer at a host time (CLOCK_MONOTONIC ns).
using PanAt = std::function<std::optional<ptu_d48e::PanEstimate>(std::int64_t host_ns)>;

/// The tilt a scan is placed with (radians, what the PTU reads; the installation's τ₀ is applied
/// in the correction), and where it came from. A sweep starts only on a tilt at rest and holds
/// one tilt: a scan whose tilt moves or differs ends it.
struct ScanTilt {
    double tilt_rad = 0.0;
    TiltSource source = TiltSource::commanded;
    bool at_rest = true;   ///< false while the tilt moves (the scan is published, in no sweep)
    bool known = true;     ///< false: the tilt moves and no reading places it (no frame)

    /// A tilt at rest where the PTU was commanded (the common case).
    ScanTilt(double commanded_rad = 0.0) : tilt_rad(commanded_rad) {}  // NOLINT: implicit on purpose
    /// The PTU's tilt model at the scan's instant.
    static ScanTilt measured(double rad, bool at_rest) {
        ScanTilt t(rad);
        t.source = TiltSource::measured;
        t.at_rest = at_rest;
        return t;
    }
    /// Moving, with no reading near the scan.
    static ScanTilt unknown() {
        ScanTilt t;
        t.source = TiltSource::measured;
        t.at_rest = false;
        t.known = false;
        return t;
    }
};

/// What the scheduler says about the tilt, for choose_scan_tilt.
struct CommandedTilt {
    double tilt_rad = 0.0;
    bool known = false;   ///< the PTU reached (or reported) tilt_rad
    bool moving = false;  ///< the scheduler's own tilt move is under way
};

/// The tilt of a scan: while either the scheduler's move or the PTU's tilt model says the tilt
/// moves, the model's value at the scan (or unknown); at rest, the commanded tilt, unless the
/// model places the tilt elsewhere by half a count or more (moved by someone else, e.g. a PTU
/// goto in software mode), when the model's value is used.
[[nodiscard]] ScanTilt choose_scan_tilt(const CommandedTilt& commanded, const std::optional<ptu_d48e::TiltEstimate>& model,
                                        double tilt_rad_per_count);

/// Why a sweep (and the half in progress) did not complete.
enum class IncompleteReason : std::uint8_t {
    lost_scans,        ///< a seq gap or sensor-stamp jump of more than max_missed_scans scans
    reconnect,         ///< the scan came from a new driver connection (Scan::connection changed)
    no_pan,            ///< pan_at had no answer, its sigma exceeded max_pan_sigma_rad, or the model restarted
    pan_stopped,       ///< |pan rate| below min_pan_rate_rad_per_s for longer than max_pan_stall_s
    pan_reversed,      ///< the centre ray's pan moved against the sweep's direction
    tilt_changed,      ///< the scan's tilt differs from the sweep's, or moves
    geometry_changed,  ///< the scan geometry (PP values, scan period) differs from the sweep's
    bad_scan,          ///< a malformed scan (sizes, steps outside the geometry, even cluster)
    interrupted,       ///< CapturePipeline::interrupt() (device state or mode change)
    restarted,         ///< CapturePipeline::restart() (e.g. the scheduler changed the tilt)
    too_long,          ///< more than max_sweep_scans scans without completing 360°
};
inline constexpr std::size_t kIncompleteReasonCount = 11;
[[nodiscard]] std::string_view to_string(IncompleteReason r) noexcept;

/// Settings of the pipeline.
struct CaptureOptions {
    /// Scans that may go missing between two consecutive scans of a sweep (by seq or by the
    /// sensor timestamp, whichever says more) without interrupting it; more is lost_scans.
    /// The sweep then simply lacks those scans (calib::Sweep's seq gaps show them).
    std::uint32_t max_missed_scans = 2;
    /// The driver's `interval` (scans the sensor skips between transmitted scans): the sensor
    /// stamp then advances by interval + 1 periods per scan without anything being lost.
    std::uint32_t sensor_interval = 0;
    /// A pan estimate less certain than this (1σ) counts as no estimate: a sanity bound for a
    /// model that lost track, not a quality gate. The PTU model's σ is dominated by the poll
    /// stamps' uncertainty times the pan rate: ~0.05° at 20°/s with ±4 ms stamps (a 9600 baud
    /// link), so the bound leaves a wide margin for faster pans and slower links.
    double max_pan_sigma_rad = 0.5 * 3.14159265358979323846 / 180.0;
    /// Below this |rate| the pan counts as stopped: no sweep starts, and a sweep in progress is
    /// interrupted (pan_stopped) once it has been stopped for max_pan_stall_s. 0 disables the stall
    /// test (step-and-scan, where the pan rests during each scan).
    double min_pan_rate_rad_per_s = 0.5 * 3.14159265358979323846 / 180.0;
    double max_pan_stall_s = 0.25;
    /// A sweep holds all its rays until 360° (45 KB per scan: 33 MB at 20°/s); a slower pan
    /// ends it incomplete (too_long) at this many scans instead of growing without bound.
    /// 4096 scans (~185 MB) completes at pan speeds down to 3.5°/s.
    std::uint32_t max_sweep_scans = 4096;
    /// Build the calib::Sweep of every 360° pan (~33 MB per sweep) and hand it to on_sweep.
    bool assemble_sweeps = true;
    /// Publish half-sweep frames (~10 MB each at 20°/s).
    bool publish_half_sweeps = true;
    /// Reuse the point buffers of half-sweep frames once their consumers release them (two
    /// spares, ~11 MB each at 20°/s, which stay resident) instead of fresh memory, which costs
    /// a page fault per 4 KiB written (per 2 MiB with huge_pages). Off by default: the control
    /// server holds a half frame while it writes it to the clients, so the next half cannot take
    /// that buffer and a recycled spare is one more 11 MB resident at every half's end (r2dlidard
    /// with a sweep client, bench/daemon_bench --sweeps: VmHWM 70 MiB recycled, 56 MiB not, no
    /// measurable CPU difference). Sweeps are not recycled.
    bool recycle_buffers = false;
    /// madvise(MADV_HUGEPAGE) on the sweep arrays and half-frame buffers (Linux transparent huge
    /// pages in "madvise" mode): one page fault per 2 MiB instead of per 4 KiB as they fill.
    bool huge_pages = true;
    /// Evaluate pan_at once more per scan (at the quarter ray) and record how far the scan's
    /// quadratic is from it (CaptureCounters::pan_interpolation_*).
    bool check_pan_interpolation = true;
    /// CLOCK_REALTIME − CLOCK_MONOTONIC in ns, for CloudFrame::stamp_unix_ns (also set_unix_offset_ns).
    std::int64_t unix_offset_ns = 0;
};

/// What is known about an assembled (or abandoned) 360° sweep.
struct SweepInfo {
    std::uint64_t id = 0;             ///< from 1, +1 per sweep started
    bool complete = false;
    std::optional<IncompleteReason> reason;  ///< set when !complete
    std::string incomplete_reason;    ///< "lost scans: sensor stamp 1234 ms after 1134 ms (3 missing)"
    std::size_t scan_count = 0;       ///< scans in the sweep (those missing within tolerance excluded)
    std::uint64_t first_seq = 0;      ///< Scan::seq of the first and last scan
    std::uint64_t last_seq = 0;
    std::uint64_t missed_scans = 0;   ///< scans lost within the tolerance
    double pan_travel_rad = 0.0;      ///< |centre pan of the last scan − of the first|
    int pan_direction = 0;            ///< +1 / −1 (0: not yet moving)
    /// The commanded tilt(s) of the sweep's scans, in order of appearance. One value for a
    /// complete sweep (a change interrupts it); the second value of an incomplete one is the
    /// tilt that interrupted it.
    std::vector<double> tilts_rad;
    std::int64_t stamp_ns = 0;        ///< host time of the first scan's step 0 (= the Sweep's epoch)
    std::int64_t end_ns = 0;          ///< host time of the last scan's last step
    std::uint64_t calibration_version_first = 0;  ///< the installation the scan frames used
    std::uint64_t calibration_version_last = 0;
};

/// Counters since construction (STATUS).
struct CaptureCounters {
    std::uint64_t scans_in = 0;           ///< on_scan calls
    std::uint64_t scans_published = 0;    ///< scan frames published
    std::uint64_t scans_rejected = 0;     ///< malformed scans (no frame)
    std::uint64_t pan_misses = 0;         ///< scans without a usable pan estimate (no frame)
    std::uint64_t scans_idle = 0;         ///< scans published while no sweep ran (pan stopped)
    std::uint64_t scans_tilt_moving = 0;  ///< scans published with a moving tilt (in no sweep)
    std::uint64_t scans_tilt_unknown = 0; ///< scans dropped: the tilt moved and nothing placed it
    std::uint64_t rays_valid = 0;         ///< points published in scan frames
    std::uint64_t rays_invalid = 0;       ///< values dropped: error codes, < DMIN, > DMAX
    std::uint64_t missed_scans = 0;       ///< scans lost (seq / stamp gaps), any size
    std::uint64_t half_sweeps_complete = 0;
    std::uint64_t half_sweeps_incomplete = 0;
    std::uint64_t sweeps_complete = 0;
    std::uint64_t sweeps_incomplete = 0;
    std::array<std::uint64_t, kIncompleteReasonCount> sweeps_incomplete_by_reason{};  ///< index: IncompleteReason
    std::uint64_t pan_interpolation_checks = 0;
    double pan_interpolation_max_error_rad = 0.0;    ///< max |quadratic − pan_at| at the check ray
    double pan_interpolation_max_error_sigma = 0.0;  ///< the same in units of the model's σ there
};

/// The sweep in progress, for STATUS.
struct SweepProgress {
    std::uint64_t id = 0;
    SweepHalf half = SweepHalf::front;
    std::size_t scan_count = 0;
    double pan_travel_rad = 0.0;
};

/// The pan angle over one scan: the quadratic through the pan model's answers at three ray times
/// (in practice the first, middle and last ray), and its σ interpolated linearly between them.
/// The PTU model is a local polynomial fit (degree ≤ 2) over its samples nearest to the asked
/// time. Asked right after the scan arrived, as the daemon asks, those are its newest samples for
/// every ray of the scan, so the quadratic is the model itself (to 1e-15 rad); asked late, the
/// per-ray model steps by a fraction of σ where its window moves and the quadratic passes between
/// the steps, as close to the true trajectory as the model (tests/daemon/test_capture.cpp
/// measures both). 3 model evaluations per scan instead of 1081.
class PanCurve {
public:
    /// The three times must be strictly increasing.
    static PanCurve through(std::int64_t t_a_ns, const ptu_d48e::PanEstimate& a, std::int64_t t_b_ns,
                            const ptu_d48e::PanEstimate& b, std::int64_t t_c_ns,
                            const ptu_d48e::PanEstimate& c) noexcept;
    /// Unwrapped pan (the model's unwrapped_rad scale) at `t_s` seconds after the middle time.
    [[nodiscard]] double unwrapped_rad(double t_s) const noexcept { return c0_ + t_s * (c1_ + (t_s - ta_s_) * c2_); }
    [[nodiscard]] double sigma_rad(double t_s) const noexcept;
    /// Seconds from the middle time to `host_ns`.
    [[nodiscard]] double seconds_from_middle(std::int64_t host_ns) const noexcept {
        return static_cast<double>(host_ns - middle_ns_) * 1e-9;
    }
    [[nodiscard]] std::int64_t middle_ns() const noexcept { return middle_ns_; }

private:
    std::int64_t middle_ns_ = 0;
    double ta_s_ = 0, tc_s_ = 0;  ///< first and last node, s from the middle
    double c0_ = 0, c1_ = 0, c2_ = 0;  ///< Newton form on the nodes (middle, first, last)
    double sa_ = 0, sb_ = 0, sc_ = 0;  ///< σ at the nodes
};

/// The capture pipeline. Single-threaded: call everything on one thread (the io thread). Sinks
/// run synchronously inside on_scan / interrupt / restart and must not throw; frames and sweeps
/// they receive are immutable and may be kept or passed to other threads.
class CapturePipeline {
public:
    struct Sinks {
        std::function<void(CloudFramePtr)> on_scan_frame;   ///< every scan with a pan estimate
        std::function<void(CloudFramePtr)> on_half_sweep;   ///< each half when finished or interrupted
        /// Each complete 360° sweep (calib::Sweep passes check(); SweepInfo::complete is true).
        std::function<void(std::shared_ptr<const calib::Sweep>, const SweepInfo&)> on_sweep;
        /// Each sweep abandoned by a fault: its raw rays are not handed over (the online bias
        /// must never run on an incomplete sweep); this says which, and why.
        std::function<void(const SweepInfo&)> on_sweep_incomplete;
    };

    CapturePipeline(CaptureOptions options, Sinks sinks);
    ~CapturePipeline();
    CapturePipeline(CapturePipeline&&) noexcept;
    CapturePipeline& operator=(CapturePipeline&&) noexcept;
    CapturePipeline(const CapturePipeline&) = delete;
    CapturePipeline& operator=(const CapturePipeline&) = delete;

    /// One scan from the UTM-30LX driver, the PTU driver's pan_at and the tilt at the scan.
    void on_scan(const utm30lx::Scan& scan, const PanAt& pan_at, const ScanTilt& tilt);

    /// The installation to correct with, from the next scan on; frames carry `calibration_version`.
    /// The sweep assembly does not depend on it (the raw rays are the same).
    void set_installation(const calib::RigInstallation& installation, std::uint64_t calibration_version);
    [[nodiscard]] const calib::RigInstallation& installation() const noexcept { return pending_installation_; }
    [[nodiscard]] std::uint64_t calibration_version() const noexcept { return pending_version_; }

    /// Ends the sweep in progress as incomplete (IncompleteReason::interrupted, `reason` as text)
    /// and publishes its half in progress as incomplete; the next scan starts a new sweep. For a
    /// device state change or a mode change. No effect without a sweep in progress.
    void interrupt(const std::string& reason);
    /// The same with IncompleteReason::restarted: start a new sweep at the next scan (after the
    /// scheduler changed the tilt, or to align a calibration sweep with its start).
    void restart();

    void set_unix_offset_ns(std::int64_t offset_ns) noexcept { options_.unix_offset_ns = offset_ns; }

    [[nodiscard]] const CaptureCounters& counters() const noexcept { return counters_; }
    [[nodiscard]] std::optional<SweepProgress> progress() const;
    [[nodiscard]] const CaptureOptions& options() const noexcept { return options_; }

private:
    struct Active;
    struct Pool;
    /// The pan over one scan: the curve through the model's three answers, the middle one.
    struct ScanPan {
        PanCurve curve;
        ptu_d48e::PanEstimate centre;
        std::int64_t centre_ns = 0;
    };
    /// Faults against the previous scan: another connection, lost scans.
    void check_continuity(const utm30lx::Scan& scan);
    /// The pan over `scan`; nullopt (the sweep faulted no_pan) without a usable estimate.
    [[nodiscard]] std::optional<ScanPan> scan_pan(const utm30lx::Scan& scan, const PanAt& pan_at);
    /// The sweep follows the pan: a model restart, reversal or stall faults it; halves and the
    /// 360° end; a new sweep starts when the pan moves.
    void follow_pan(const utm30lx::Scan& scan, const ScanTilt& tilt, const ScanPan& pan);
    /// The scan's rays on the step grid, corrected; returns the valid ones, `values` those placed.
    std::size_t place_rays(const utm30lx::Scan& scan, const PanCurve& curve, double tilt_rad, std::size_t& values);
    [[nodiscard]] std::shared_ptr<CloudFrame> scan_frame(const utm30lx::Scan& scan, const ScanTilt& tilt,
                                                         std::size_t valid, std::size_t values) const;
    /// A tilt that moves or differs from the sweep's ends it.
    void check_tilt(const ScanTilt& tilt);
    /// The scan into the sweep in progress: its info, its half frame and its raw rays.
    void add_to_sweep(const utm30lx::Scan& scan, double tilt_rad, double centre_rad, const CloudFrame& frame);
    [[nodiscard]] std::shared_ptr<CloudFrame> new_half_frame(std::size_t reserve_points);
    void fault(IncompleteReason reason, std::string detail);
    /// No sweep starts on a moving tilt.
    void start_sweep(const utm30lx::Scan& scan, const ScanTilt& tilt, double centre_rad, double rate_rad_per_s);
    void finish_half(bool complete, const std::string& reason);
    void finish_sweep();
    void ensure_corrector(const std::shared_ptr<const calib::ScanGeometry>& geometry);
    void append_to_sweep(const utm30lx::Scan& scan, double tilt_rad);
    [[nodiscard]] Result<> validate(const utm30lx::Scan& scan) const;

    CaptureOptions options_;
    Sinks sinks_;
    CaptureCounters counters_;

    calib::RigInstallation pending_installation_;
    std::uint64_t pending_version_ = 0;
    std::uint64_t applied_version_ = 0;
    std::optional<calib::Corrector> corrector_;
    std::shared_ptr<const calib::ScanGeometry> corrector_geometry_;
    bool corrector_stale_ = true;

    // The previous scan (fault detection across scans, in or out of a sweep).
    bool have_previous_ = false;
    std::uint64_t previous_seq_ = 0;
    std::uint64_t previous_connection_ = 0;
    std::uint64_t previous_stamp_ms_ = 0;
    bool previous_pan_ok_ = false;
    double previous_centre_rad_ = 0.0;
    double previous_centre_wrapped_rad_ = 0.0;

    std::unique_ptr<Active> active_;  ///< the sweep in progress; null when none
    std::shared_ptr<Pool> pool_;      ///< shared with the deleters of handed-over sweeps and halves
    std::uint64_t next_sweep_id_ = 1;
    std::size_t last_half_points_ = 0;  ///< capacity hint for the next half
    std::size_t last_sweep_scans_ = 0;  ///< capacity hint for the next sweep

    // Per-scan buffers, sized to the geometry's steps once (no per-scan allocation).
    Eigen::ArrayXd range_m_;       ///< the reading per grid step (NaN: none), as reported
    Eigen::ArrayXd pan_true_rad_;  ///< pan at the ray's true firing time (reported − latency)
    Eigen::ArrayXd pan_reported_rad_;
    Eigen::ArrayXd pan_sigma_rad_;
    Eigen::Array<std::uint16_t, Eigen::Dynamic, 1> intensity_;
    Eigen::Array<std::int64_t, Eigen::Dynamic, 1> time_ns_;  ///< reported host time per grid step
    Eigen::Matrix3Xd points_m_;
};

// ---- recording -------------------------------------------------------------------------------

struct RecorderOptions {
    std::filesystem::path directory;  ///< must exist; files are "sweep-<UTC time>-<id>.r2dsweep"
    std::size_t keep_files = 20;      ///< newest K sweep files kept (>= 1); older ones are deleted
    std::string source = "r2dlidard";  ///< the file's `source`
    std::string device;               ///< the file's `device` (e.g. the LIDAR's serial)
};

/// The outcome of one recording. Never an exception.
struct RecordResult {
    std::optional<std::filesystem::path> path;  ///< the file written; nullopt on failure
    std::string error;                          ///< why not ("" on success)
    std::vector<std::string> warnings;          ///< e.g. an old file that could not be deleted
};

/// Writes complete sweeps as sweep files (docs/sweep-file.md) atomically into a directory and
/// keeps the newest K. Blocking file I/O (~33 MB, fsync): call record() on the daemon's worker
/// thread, with the shared_ptr the pipeline handed over. One recorder per directory; record() is
/// not reentrant (serialise calls, e.g. one worker).
class SweepRecorder {
public:
    explicit SweepRecorder(RecorderOptions options);

    /// Writes `sweep` (must pass check(): the pipeline's complete sweeps do) with `info` as notes;
    /// `unix_ns` (the sweep's start on the system clock) names the file and sets created_utc.
    [[nodiscard]] RecordResult record(const calib::Sweep& sweep, const SweepInfo& info, std::int64_t unix_ns);

    /// The sweep files in the directory, oldest first (by name, which sorts by time).
    [[nodiscard]] std::vector<std::filesystem::path> files(std::string* error = nullptr) const;
    /// The file name record() uses.
    [[nodiscard]] static std::string file_name(std::int64_t unix_ns, std::uint64_t sweep_id);

    [[nodiscard]] const RecorderOptions& options() const noexcept { return options_; }

private:
    RecorderOptions options_;
};

}  // namespace r2d::daemon
