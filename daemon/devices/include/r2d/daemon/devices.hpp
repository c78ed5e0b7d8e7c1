// The two devices as the daemon sees them: a LIDAR source that streams scans and reports its
// state, and a pan-tilt unit that takes motion commands and answers where its pan was at any host
// instant. r2dlidard's are the Asio drivers (utm30lx, ptu_d48e) behind thin adapters; the
// in-process tests' are scripted fakes on a manual clock (device_factory.hpp makes them from the
// configuration).
#pragma once

#include "r2d/ptu_d48e/driver.hpp"
#include "r2d/utm30lx/driver.hpp"

#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <utility>

namespace r2d::daemon {

/// A UTM-30LX: scans and state changes go to the sinks given to the factory, on the io thread.
class LidarSource {
public:
    using ScanSink = std::function<void(const utm30lx::Scan&)>;
    using StateSink = std::function<void(utm30lx::State, const std::string& reason)>;

    virtual ~LidarSource() = default;
    /// Opens the device and starts streaming (asynchronously).
    virtual void start() = 0;
    /// Stops streaming and closes the device.
    virtual void stop() = 0;
    /// In backoff: try to open now (a USB arrival). True when an open started.
    virtual bool retry_now() = 0;
    [[nodiscard]] virtual utm30lx::Status status() const = 0;
};

/// A PTU-D48E: the commands of ptu_d48e::PtuDriver that the daemon uses, with its pan model.
class PanTiltUnit {
public:
    using Completion = ptu_d48e::PtuDriver::Completion;
    using StateSink = std::function<void(ptu_d48e::State, const std::string& reason)>;
    using LimitSink = std::function<void(ptu::Axis)>;

    virtual ~PanTiltUnit() = default;
    virtual void start() = 0;
    /// Fails queued commands with `stopped`, closes the device.
    virtual void stop() = 0;
    virtual bool retry_now() = 0;
    [[nodiscard]] virtual ptu_d48e::Status status() const = 0;
    /// The pan angle at host time `host_ns`; nullopt without a model.
    [[nodiscard]] virtual std::optional<ptu_d48e::PanEstimate> pan_at(std::int64_t host_ns) const = 0;
    /// The tilt at host time `host_ns` (ptu_d48e/tilt_model.hpp); nullopt when not known.
    [[nodiscard]] virtual std::optional<ptu_d48e::TiltEstimate> tilt_at(std::int64_t host_ns) const = 0;

    virtual void move_to(ptu::Axis axis, std::int32_t counts, bool await, Completion done) = 0;
    virtual void move_to_deg(ptu::Axis axis, double degrees, bool await, Completion done) = 0;
    virtual void set_speed(ptu::Axis axis, std::int32_t pos_per_s, Completion done) = 0;
    virtual void pan_continuous(double deg_per_s, Completion done) = 0;
    virtual void halt(Completion done) = 0;
    /// Homes the axis (R P, R T, R): after a limit hit its position is not to be trusted.
    virtual void reset(ptu::ResetTarget target, Completion done) = 0;
    virtual void raw(const std::string& request, std::chrono::milliseconds timeout, Completion done) = 0;
};

/// The pan-tilt unit of a PtuDriver (owned elsewhere: the scheduler's tests; by DriverFactory's units).
class PtuDriverUnit : public PanTiltUnit {
public:
    explicit PtuDriverUnit(ptu_d48e::PtuDriver& driver) : driver_(driver) {}
    void start() override { driver_.start(); }
    void stop() override { driver_.stop(); }
    bool retry_now() override { return driver_.retry_now(); }
    [[nodiscard]] ptu_d48e::Status status() const override { return driver_.status(); }
    [[nodiscard]] std::optional<ptu_d48e::PanEstimate> pan_at(std::int64_t host_ns) const override {
        return driver_.pan_at(host_ns);
    }
    [[nodiscard]] std::optional<ptu_d48e::TiltEstimate> tilt_at(std::int64_t host_ns) const override {
        return driver_.tilt_at(host_ns);
    }
    void move_to(ptu::Axis axis, std::int32_t counts, bool await, Completion done) override {
        driver_.move_to(axis, counts, await, std::move(done));
    }
    void move_to_deg(ptu::Axis axis, double degrees, bool await, Completion done) override {
        driver_.move_to_deg(axis, degrees, await, std::move(done));
    }
    void set_speed(ptu::Axis axis, std::int32_t pos_per_s, Completion done) override {
        driver_.set_speed(axis, pos_per_s, std::move(done));
    }
    void pan_continuous(double deg_per_s, Completion done) override { driver_.pan_continuous(deg_per_s, std::move(done)); }
    void halt(Completion done) override { driver_.halt(std::move(done)); }
    void reset(ptu::ResetTarget target, Completion done) override { driver_.reset(target, std::move(done)); }
    void raw(const std::string& request, std::chrono::milliseconds timeout, Completion done) override {
        driver_.raw(request, timeout, std::move(done));
    }

private:
    ptu_d48e::PtuDriver& driver_;
};

}  // namespace r2d::daemon
