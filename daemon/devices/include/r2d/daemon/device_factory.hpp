// Where the daemon's devices come from: a factory makes the LIDAR source and the pan-tilt unit of
// a configuration, so the daemon can reopen one when its settings change. r2dlidard's is
// DriverFactory (the Asio drivers on serial ports or TCP); the in-process tests bring fakes.
#pragma once

#include "r2d/daemon/config.hpp"
#include "r2d/daemon/devices.hpp"

#include <boost/asio/io_context.hpp>

#include <memory>

namespace r2d::daemon {

/// Makes the devices of a configuration. The sinks run on the io thread.
class DeviceFactory {
public:
    virtual ~DeviceFactory() = default;
    [[nodiscard]] virtual std::unique_ptr<LidarSource> lidar(const LidarSection& config, LidarSource::ScanSink on_scan,
                                                             LidarSource::StateSink on_state) = 0;
    [[nodiscard]] virtual std::unique_ptr<PanTiltUnit> ptu(const PtuSection& config, PanTiltUnit::StateSink on_state,
                                                           PanTiltUnit::LimitSink on_limit) = 0;
};

/// r2dlidard's devices: the Asio drivers on serial ports or TCP (docs/config.md [lidar], [ptu]).
class DriverFactory final : public DeviceFactory {
public:
    explicit DriverFactory(boost::asio::io_context& io) : io_(io) {}
    [[nodiscard]] std::unique_ptr<LidarSource> lidar(const LidarSection& config, LidarSource::ScanSink on_scan,
                                                     LidarSource::StateSink on_state) override;
    [[nodiscard]] std::unique_ptr<PanTiltUnit> ptu(const PtuSection& config, PanTiltUnit::StateSink on_state,
                                                   PanTiltUnit::LimitSink on_limit) override;

private:
    boost::asio::io_context& io_;
};

}  // namespace r2d::daemon
