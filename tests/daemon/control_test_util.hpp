// An in-process control server for the tests and the benchmark: a temporary unix socket bound
// through notify.hpp's open_unix_listener (the daemon's own path), the io_context on its own
// thread, a scripted backend that records what it was asked, and frames with known points.
#pragma once

#include "daemon_test_util.hpp"
#include "r2d/client/connection.hpp"
#include "r2d/daemon/cloud.hpp"
#include "r2d/daemon/control_server.hpp"
#include "r2d/daemon/notify.hpp"

#include <boost/asio/executor_work_guard.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/post.hpp>

#include <fcntl.h>

#include <chrono>
#include <functional>
#include <future>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

namespace r2d::test {

/// Answers like a daemon would, and records the validated requests it received.
struct FakeBackend : daemon::ControlBackend {
    std::vector<client::ModeRequest> modes;
    std::vector<client::CalibrateRequest> calibrations;
    std::vector<client::PtuRequest> ptu_requests;
    bool calibrating = false;
    bool throw_from_status = false;
    std::optional<nlohmann::json> status_object;  ///< what status() answers instead, when set

    nlohmann::json version() override { return {{"release", "test-1.2.3"}}; }
    nlohmann::json status() override {
        if (throw_from_status) throw std::runtime_error("status exploded");
        if (status_object) return *status_object;
        return {{"mode", "idle"}, {"calibrating", calibrating}};
    }
    nlohmann::json devices() override {
        return nlohmann::json::array({{{"name", "lidar"}, {"model", "UTM-30LX"}, {"state", "streaming"}, {"scan_rate_hz", 40.0}},
                                      {{"name", "ptu"}, {"model", "PTU-D48E"}, {"state", "absent"}}});
    }
    nlohmann::json config() override { return {{"lidar", {{"device", "/dev/r2dlidard/lidar"}}}, {"pan", {{"speed_deg_s", 20.0}}}}; }
    daemon::Reply mode(const client::ModeRequest& r) override {
        modes.push_back(r);
        // The device's own limit, tighter than the protocol's (0, 100].
        if (r.speed_deg_s && *r.speed_deg_s > 50.0) return daemon::refuse("speed_deg_s", "above the PTU's 50 deg/s");
        nlohmann::json j;
        if (r.mode) j["mode"] = client::to_string(*r.mode);
        if (r.speed_deg_s) j["speed_deg_s"] = *r.speed_deg_s;
        return j;
    }
    daemon::Reply calibrate(const client::CalibrateRequest& r) override {
        calibrations.push_back(r);
        switch (r.action) {
        case client::CalibrateAction::start:
            if (calibrating) return daemon::refuse("action", "a calibration is already running");
            calibrating = true;
            return nlohmann::json{{"state", "started"}, {"sweeps", r.sweeps.value_or(1)}};
        case client::CalibrateAction::cancel:
            if (!calibrating) return daemon::refuse("action", "no calibration is running");
            calibrating = false;
            return nlohmann::json{{"state", "cancelled"}};
        case client::CalibrateAction::query: return nlohmann::json{{"state", calibrating ? "running" : "idle"}};
        }
        return nlohmann::json::object();
    }
    daemon::Reply ptu(const client::PtuRequest& r) override {
        ptu_requests.push_back(r);
        if (r.tilt_deg && (*r.tilt_deg < -47.0 || *r.tilt_deg > 31.0))
            return daemon::refuse("tilt_deg", "outside the PTU's tilt range [-47, 31]");
        nlohmann::json j = {{"action", client::to_string(r.action)}};
        if (r.pan_deg) j["pan_deg"] = *r.pan_deg;
        if (r.tilt_deg) j["tilt_deg"] = *r.tilt_deg;
        return j;
    }
};

/// A frame whose points are a function of (scan, index), so a client can check every value.
inline daemon::CloudFramePtr make_frame(daemon::CloudKind kind, std::uint64_t seq, std::size_t points) {
    auto f = std::make_shared<daemon::CloudFrame>();
    f->kind = kind;
    f->sweep_id = seq / 720 + 1;
    f->half = (seq / 360) % 2 == 0 ? daemon::SweepHalf::front : daemon::SweepHalf::followed;
    f->stamp_ns = static_cast<std::int64_t>(1'000'000'000 + seq * 25'000'000);
    f->stamp_unix_ns = f->stamp_ns + 1'700'000'000'000'000'000;
    f->received_ns = f->stamp_ns + 26'000'000;  // the last ray of a 25 ms scan, read 1 ms later
    f->first_scan = seq;
    f->last_scan = seq;
    f->calibration_version = 3;
    f->points.resize(points);
    for (std::size_t i = 0; i < points; ++i) {
        daemon::CloudPoint& p = f->points[i];
        p.x_m = static_cast<float>(seq) + 0.001F * static_cast<float>(i);
        p.y_m = -0.5F * static_cast<float>(i);
        p.z_m = 1.25F + static_cast<float>(i % 7);
        p.intensity = static_cast<float>(i * 3);
        p.t_s = 25e-6F * static_cast<float>(i);
        p.scan = static_cast<std::uint32_t>(seq);
        p.beam = static_cast<std::uint16_t>(i % 1081);
    }
    return f;
}

/// The server on a temporary socket with its io_context on a thread. Use on_io() for anything
/// that touches the server (it lives on the io thread, as in the daemon).
class ServerFixture {
public:
    explicit ServerFixture(daemon::ControlServerOptions options = {})
        : socket_path_((dir_ / "r2dlidard.sock").string()), guard_(io_.get_executor()) {
        server_ = std::make_unique<daemon::ControlServer>(io_, backend, options);
        std::vector<daemon::ListenFd> none;
        auto opened = daemon::open_unix_listener(none, "control", socket_path_, 0600);
        if (!opened) throw std::runtime_error(opened.error().message);
        listener_ = std::move(*opened);
        // The listener keeps its fd (and unlinks the node at the end); the server gets a duplicate.
        if (auto adopted = server_->listen_unix_fd(::fcntl(listener_.fd(), F_DUPFD_CLOEXEC, 3)); !adopted)
            throw std::runtime_error(adopted.error().message);
        thread_ = std::thread([this] { io_.run(); });
    }
    ServerFixture(const ServerFixture&) = delete;
    ServerFixture& operator=(const ServerFixture&) = delete;
    ~ServerFixture() {
        on_io([this] {
            server_->stop();
            server_.reset();
        });
        guard_.reset();
        thread_.join();
    }

    template <class F>
    auto on_io(F f) -> decltype(f()) {
        std::packaged_task<decltype(f())()> task(std::move(f));
        auto result = task.get_future();
        boost::asio::post(io_, [&task] { task(); });
        return result.get();
    }

    [[nodiscard]] client::Connection connect() const { return client::Connection::connect_unix(socket_path_, std::chrono::seconds(10)); }
    [[nodiscard]] const std::string& socket_path() const noexcept { return socket_path_; }
    daemon::ControlServerStats stats() {
        return on_io([this] { return server_->stats(); });
    }
    daemon::ControlServer& server() noexcept { return *server_; }
    boost::asio::io_context& io() noexcept { return io_; }

    /// Polls `done` (on the io thread) until it holds or `limit` passes; returns whether it held.
    /// The limit is generous: it only bounds a hang, it is not what the test measures.
    bool wait_until(const std::function<bool(const daemon::ControlServerStats&)>& done,
                    std::chrono::milliseconds limit = std::chrono::seconds(20)) {
        const auto end = std::chrono::steady_clock::now() + limit;
        while (std::chrono::steady_clock::now() < end) {
            if (done(stats())) return true;
            std::this_thread::sleep_for(std::chrono::milliseconds(5));
        }
        return done(stats());
    }
    /// Every connection closed and every session object gone.
    bool wait_all_closed() {
        return wait_until([](const daemon::ControlServerStats& s) { return s.clients == 0 && s.sessions_alive == 0; });
    }

    FakeBackend backend;

private:
    TempDir dir_;
    std::string socket_path_;
    boost::asio::io_context io_;
    boost::asio::executor_work_guard<boost::asio::io_context::executor_type> guard_;
    std::unique_ptr<daemon::ControlServer> server_;
    daemon::UnixListener listener_;
    std::thread thread_;
};

/// Bounds a hang only: every read in the tests expects an answer well before it.
inline constexpr std::chrono::seconds kReadLimit{10};

/// Sends one raw line and returns the next message.
inline client::Message ask_raw(client::Connection& c, const std::string& line) {
    c.send_raw(line + "\n");
    return c.read(kReadLimit);
}

}  // namespace r2d::test
