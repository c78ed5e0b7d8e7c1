#include "r2d/daemon/device_factory.hpp"

#include "r2d/transport/serial.hpp"
#include "r2d/transport/tcp.hpp"

#include <cmath>
#include <utility>

namespace r2d::daemon {

namespace {

std::unique_ptr<transport::Transport> make_transport(boost::asio::io_context& io, const DeviceAddress& address,
                                                     unsigned serial_baud) {
    if (address.is_tcp())
        return std::make_unique<transport::TcpTransport>(io, address.host, std::to_string(address.port));
    transport::SerialOptions o;
    o.baud = serial_baud;
    return std::make_unique<transport::SerialTransport>(io, address.path, o);
}

utm30lx::DriverOptions lidar_options(const LidarSection& s) {
    utm30lx::DriverOptions o;
    o.scan_command = s.scan_command == ScanCommand::me ? scip::Command::me : scip::Command::md;
    o.stamp_at_rear = s.stamp_at_rear;
    o.clock_period = std::chrono::milliseconds(static_cast<std::int64_t>(std::llround(s.clock_period_s * 1000.0)));
    o.stream_timeout = std::chrono::milliseconds(s.stream_timeout_ms);
    o.request_timeout = std::chrono::milliseconds(s.request_timeout_ms);
    o.backoff_initial = std::chrono::milliseconds(s.backoff_initial_ms);
    o.backoff_max = std::chrono::milliseconds(s.backoff_max_ms);
    return o;
}

ptu_d48e::DriverOptions ptu_options(const PtuSection& s) {
    ptu_d48e::DriverOptions o;
    o.link_baud = static_cast<unsigned>(s.baud);
    o.request_paced = s.request_paced_effective();
    o.poll_period = std::chrono::milliseconds(s.poll_period_ms);
    o.query_timeout = std::chrono::milliseconds(s.query_timeout_ms);
    o.backoff_initial = std::chrono::milliseconds(s.backoff_initial_ms);
    o.backoff_max = std::chrono::milliseconds(s.backoff_max_ms);
    return o;
}

class Utm30lxSource final : public LidarSource {
public:
    Utm30lxSource(boost::asio::io_context& io, const LidarSection& c, ScanSink on_scan, StateSink on_state)
        : driver_(io, make_transport(io, c.device, 115200), lidar_options(c), std::move(on_scan), std::move(on_state)) {}
    void start() override { driver_.start(); }
    void stop() override { driver_.stop(); }
    bool retry_now() override { return driver_.retry_now(); }
    [[nodiscard]] utm30lx::Status status() const override { return driver_.status(); }

private:
    utm30lx::Utm30lxDriver driver_;
};

/// Holds the driver ahead of the PtuDriverUnit base that refers to it.
struct PtuDriverHolder {
    PtuDriverHolder(boost::asio::io_context& io, const PtuSection& c, PanTiltUnit::StateSink on_state,
                    PanTiltUnit::LimitSink on_limit)
        : driver(io, make_transport(io, c.device, static_cast<unsigned>(c.baud)), ptu_options(c), std::move(on_state),
                 std::move(on_limit)) {}
    ptu_d48e::PtuDriver driver;
};

/// The unit of a driver it owns.
class OwnedPtu final : private PtuDriverHolder, public PtuDriverUnit {
public:
    OwnedPtu(boost::asio::io_context& io, const PtuSection& c, StateSink on_state, LimitSink on_limit)
        : PtuDriverHolder(io, c, std::move(on_state), std::move(on_limit)), PtuDriverUnit(driver) {}
};

}  // namespace

std::unique_ptr<LidarSource> DriverFactory::lidar(const LidarSection& config, LidarSource::ScanSink on_scan,
                                                  LidarSource::StateSink on_state) {
    return std::make_unique<Utm30lxSource>(io_, config, std::move(on_scan), std::move(on_state));
}

std::unique_ptr<PanTiltUnit> DriverFactory::ptu(const PtuSection& config, PanTiltUnit::StateSink on_state,
                                                PanTiltUnit::LimitSink on_limit) {
    return std::make_unique<OwnedPtu>(io_, config, std::move(on_state), std::move(on_limit));
}

}  // namespace r2d::daemon
