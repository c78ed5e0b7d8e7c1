// The scanner as r2dlidard runs it: the LIDAR source and the pan-tilt unit (made by the device
// factory), the sweep scheduler driving the unit, the capture pipeline joining each scan with the
// pan model, the sweep recorder and USB hotplug. It routes the devices' events (state changes,
// limits, faults interrupt the sweep in progress; DEVICE and SWEEP events) and hands each complete
// sweep on. Reopens a device whose settings changed. Used on the io thread only.
#pragma once

#include "r2d/daemon/applied_calibration.hpp"
#include "r2d/daemon/capture.hpp"
#include "r2d/daemon/clock.hpp"
#include "r2d/daemon/config.hpp"
#include "r2d/daemon/device_factory.hpp"
#include "r2d/daemon/hotplug.hpp"
#include "r2d/daemon/sweep_scheduler.hpp"
#include "r2d/daemon/worker.hpp"

#include "r2d/common/log.hpp"

#include <boost/asio/io_context.hpp>
#include <nlohmann/json.hpp>

#include <functional>
#include <memory>
#include <optional>
#include <string>

namespace r2d::daemon {

class Rig {
public:
    struct Callbacks {
        std::function<void(const nlohmann::json&)> publish;  ///< DEVICE and SWEEP events
        std::function<void(CloudFramePtr)> publish_cloud;    ///< scan and half-sweep frames
        std::function<void()> status_changed;                ///< a device changed state
        /// Whether scans are taken (not while the daemon stops).
        std::function<bool()> capturing;
        /// A complete 360° sweep, after its SWEEP event and its recording.
        std::function<void(std::shared_ptr<const calib::Sweep>, const SweepInfo&)> sweep;
        /// The pan-tilt unit is ready: its tilt axis as it reported it.
        std::function<void(std::optional<TiltAxisUnit>)> ptu_ready;
    };

    /// `config` is the daemon's (read again on reopen()).
    Rig(boost::asio::io_context& io, Clock& clock, DeviceFactory& devices, JobQueue& jobs, const DaemonConfig& config,
        const AppliedCalibration& applied, Callbacks callbacks);
    ~Rig();
    Rig(const Rig&) = delete;
    Rig& operator=(const Rig&) = delete;

    /// Opens both devices and starts capturing; `usb_hotplug`: watch USB arrivals too.
    void start(bool usb_hotplug);
    /// Stops hotplug, the scheduler and both devices (the pan as it is: halt() it first).
    void stop();

    /// The configuration changed: `lidar` / `ptu` reopen that device; otherwise the scheduler
    /// takes the new settings (`motion_changed`: the sweep in progress restarts).
    void reconfigure(bool lidar, bool ptu, bool motion_changed);
    /// The scheduler's settings with a new continuous pan speed; the error when refused.
    [[nodiscard]] Result<> set_speed(double speed_deg_s);
    /// Moves the pan for `capturing` (the daemon's capture and calibrate modes) or halts it.
    void set_motion(bool capturing);
    /// The sweep in progress starts again at the next scan (a mode change).
    void restart_sweep();
    /// The installation changed (AppliedCalibration's): the clouds and the tilt follow.
    void apply_installation();
    /// (Re)makes the sweep recorder from [record].
    void make_recorder();

    [[nodiscard]] PanTiltUnit* ptu() noexcept { return ptu_.get(); }
    [[nodiscard]] const PanTiltUnit* ptu() const noexcept { return ptu_.get(); }
    [[nodiscard]] const LidarSource* lidar() const noexcept { return lidar_.get(); }
    [[nodiscard]] const CapturePipeline* capture() const noexcept { return capture_ ? &*capture_ : nullptr; }
    [[nodiscard]] const SweepScheduler* scheduler() const noexcept { return scheduler_.get(); }
    [[nodiscard]] const HotplugMonitor* hotplug() const noexcept { return hotplug_.get(); }
    /// The tilt axis as the unit reported it; nullopt before.
    [[nodiscard]] std::optional<TiltAxisUnit> tilt_unit() const;
    /// Refreshes the capture's CLOCK_REALTIME − CLOCK_MONOTONIC (the status tick).
    void refresh_unix_offset();

private:
    void make_lidar();
    void make_ptu();
    void make_scheduler();
    void make_hotplug();
    CapturePipeline::Sinks capture_sinks();
    void on_scan(const utm30lx::Scan& scan);
    /// The tilt the scan is placed with: the scheduler's and the PTU's tilt model's word.
    [[nodiscard]] ScanTilt scan_tilt(const utm30lx::Scan& scan) const;
    void on_lidar_state(utm30lx::State state, const std::string& reason);
    void on_ptu_state(ptu_d48e::State state, const std::string& reason);
    void on_ptu_limit(ptu::Axis axis);
    void on_sweep(std::shared_ptr<const calib::Sweep> sweep, const SweepInfo& info);
    void record(const std::shared_ptr<const calib::Sweep>& sweep, const SweepInfo& info);

    boost::asio::io_context& io_;
    Clock& clock_;
    DeviceFactory& devices_;
    JobQueue& jobs_;
    const DaemonConfig& config_;
    const AppliedCalibration& applied_;
    Callbacks callbacks_;
    log::Logger logger_{"r2dlidard"};
    log::Throttle throttle_;

    std::unique_ptr<LidarSource> lidar_;
    std::unique_ptr<PanTiltUnit> ptu_;
    std::unique_ptr<SweepScheduler> scheduler_;
    std::optional<CapturePipeline> capture_;
    PanAt pan_at_;
    std::shared_ptr<SweepRecorder> recorder_;
    std::unique_ptr<HotplugMonitor> hotplug_;
    bool capturing_motion_ = false;
    /// The PTU's tilt position in radians, from its TR when it last became ready (0 before).
    double tilt_rad_per_count_ = 0.0;
    /// Posted work and job results reach this object only while it exists.
    std::shared_ptr<int> token_ = std::make_shared<int>(0);
};

}  // namespace r2d::daemon
