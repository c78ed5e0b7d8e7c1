// A PTU-D48E driver on its own io thread against a running r2dsim, and r2dsim's PTU truth file:
// shared by the PTU driver's end-to-end tests and the daemon's scheduler tests. Header-only (the
// tests that include it link r2d_ptu_d48e and nlohmann_json; r2d_test_support does not).
#pragma once

#include "r2d/ptu_d48e/driver.hpp"
#include "r2d/transport/transport.hpp"

#include <boost/asio/executor_work_guard.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/post.hpp>
#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <functional>
#include <future>
#include <memory>
#include <string>
#include <thread>
#include <unistd.h>
#include <vector>

namespace r2d::test_support {

/// A fresh path in the temporary directory: `stem`-pid-n.
inline std::string temp_path(const std::string& stem) {
    static std::atomic<int> n{0};
    return (std::filesystem::temp_directory_path() / (stem + "-" + std::to_string(::getpid()) + "-" + std::to_string(n++))).string();
}

/// Driver options for r2dsim: it paces only what the unit sends; polls back to back; short backoff.
inline ptu_d48e::DriverOptions e2e_options() {
    ptu_d48e::DriverOptions o;
    o.request_paced = false;
    o.poll_period = std::chrono::milliseconds(0);
    o.backoff_initial = std::chrono::milliseconds(100);
    o.backoff_max = std::chrono::milliseconds(500);
    return o;
}

/// The driver on its own io thread. `on_state` (optional) runs on the io thread.
class Live {
public:
    using Maker = std::function<std::unique_ptr<transport::Transport>(boost::asio::io_context&)>;
    Live(const Maker& make, ptu_d48e::DriverOptions o, ptu_d48e::PtuDriver::StateSink on_state = {})
        : work_(boost::asio::make_work_guard(io_)),
          driver_(io_, make(io_), o, std::move(on_state), [this](ptu_d48e::Axis) { ++limit_events; }) {
        driver_.start();
        thread_ = std::thread([this] { io_.run(); });
    }
    ~Live() {
        std::promise<void> done;
        boost::asio::post(io_, [&] {
            driver_.stop();
            done.set_value();
        });
        done.get_future().wait_for(std::chrono::seconds(2));
        work_.reset();
        io_.stop();
        thread_.join();
    }
    Live(const Live&) = delete;
    Live& operator=(const Live&) = delete;

    [[nodiscard]] ptu_d48e::Status status() const { return driver_.status(); }
    bool wait(const std::function<bool(const ptu_d48e::Status&)>& pred, std::chrono::milliseconds limit) const {
        const auto end = std::chrono::steady_clock::now() + limit;
        while (std::chrono::steady_clock::now() < end) {
            if (pred(status())) return true;
            std::this_thread::sleep_for(std::chrono::milliseconds(20));
        }
        return pred(status());
    }
    /// Runs a command on the io thread and waits for its result.
    ptu_d48e::CommandResult run(const std::function<void(ptu_d48e::PtuDriver&, ptu_d48e::PtuDriver::Completion)>& cmd,
                                std::chrono::milliseconds limit = std::chrono::seconds(15)) {
        auto p = std::make_shared<std::promise<ptu_d48e::CommandResult>>();
        auto f = p->get_future();
        boost::asio::post(io_, [this, cmd, p] { cmd(driver_, [p](const ptu_d48e::CommandResult& r) { p->set_value(r); }); });
        if (f.wait_for(limit) != std::future_status::ready)
            return ptu_d48e::CommandResult{ptu_d48e::CommandErrorKind::timeout, "test", "no completion", {}, {}};
        return f.get();
    }
    /// Runs `fn` on the io thread and waits for it (objects that live on the io thread are
    /// built and destroyed this way).
    void on_io(const std::function<void()>& fn) {
        std::promise<void> done;
        boost::asio::post(io_, [&] {
            fn();
            done.set_value();
        });
        done.get_future().wait();
    }
    [[nodiscard]] std::optional<ptu_d48e::PanEstimate> pan_at(std::int64_t t) const { return driver_.pan_at(t); }
    [[nodiscard]] std::optional<ptu_d48e::TiltEstimate> tilt_at(std::int64_t t) const { return driver_.tilt_at(t); }
    [[nodiscard]] boost::asio::io_context& io() noexcept { return io_; }
    /// Use on the io thread only.
    [[nodiscard]] ptu_d48e::PtuDriver& driver() noexcept { return driver_; }
    std::atomic<int> limit_events{0};

private:
    boost::asio::io_context io_;
    boost::asio::executor_work_guard<boost::asio::io_context::executor_type> work_;
    ptu_d48e::PtuDriver driver_;
    std::thread thread_;
};

/// One line of r2dsim's --ptu-truth file (ptu_server.hpp: ptu_truth_json_line).
struct TruthLine {
    std::int64_t host_ns = 0;
    double pan_rad = 0.0;
    std::int64_t pan_counts = 0, tilt_counts = 0;
    double tilt_rad = 0.0;
    double pan_vel_pos_per_s = 0.0, tilt_vel_pos_per_s = 0.0;
};

/// The truth file's complete lines (it may be read while r2dsim still writes it: the read stops
/// at the first line that does not parse).
inline std::vector<TruthLine> read_truth(const std::string& path) {
    std::vector<TruthLine> out;
    std::ifstream in(path);
    for (std::string l; std::getline(in, l);) {
        try {
            const auto j = nlohmann::json::parse(l);
            TruthLine t;
            t.host_ns = j.at("host_ns").get<std::int64_t>();
            t.pan_rad = j.at("pan_rad").get<double>();
            t.pan_counts = j.value("pan_counts", std::int64_t{0});
            t.tilt_counts = j.value("tilt_counts", std::int64_t{0});
            t.tilt_rad = j.value("tilt_rad", 0.0);
            t.pan_vel_pos_per_s = j.value("pan_vel_pos_per_s", 0.0);
            t.tilt_vel_pos_per_s = j.value("tilt_vel_pos_per_s", 0.0);
            out.push_back(t);
        } catch (const std::exception&) {
            break;
        }
    }
    return out;
}

/// The truth lines around host time `t` and where `t` falls between them (requires `t` inside
/// the file).
struct TruthBracket {
    const TruthLine& a;
    const TruthLine& b;
    double f;
};
inline TruthBracket truth_bracket(const std::vector<TruthLine>& truth, std::int64_t t) {
    auto it = std::lower_bound(truth.begin(), truth.end(), t, [](const TruthLine& a, std::int64_t x) { return a.host_ns < x; });
    REQUIRE(it != truth.begin());
    REQUIRE(it != truth.end());
    const auto& b = *it;
    const auto& a = *(it - 1);
    return {a, b, static_cast<double>(t - a.host_ns) / static_cast<double>(b.host_ns - a.host_ns)};
}

/// The true pan angle at host time `t`, interpolated.
inline double truth_at(const std::vector<TruthLine>& truth, std::int64_t t) {
    const TruthBracket k = truth_bracket(truth, t);
    return k.a.pan_rad + k.f * ptu_d48e::wrap_pi(k.b.pan_rad - k.a.pan_rad);
}

/// The true tilt at host time `t`, interpolated.
inline double truth_tilt_at(const std::vector<TruthLine>& truth, std::int64_t t) {
    const TruthBracket k = truth_bracket(truth, t);
    return k.a.tilt_rad + k.f * (k.b.tilt_rad - k.a.tilt_rad);
}

/// How far the model's speed may be from the commanded one. 6 %: a fit spans a few polls, so
/// a millisecond of stamp jitter moves its speed by a few per cent, and a wrong model (units,
/// wrap) by far more. When the model's own sigma says its samples were noisier than that (a
/// loaded host stamps late; the halfwidths grow), five of those sigmas.
inline double rate_tolerance_rad_per_s(const ptu_d48e::PanEstimate& e, double commanded_rad_per_s) {
    return std::max(0.06 * std::abs(commanded_rad_per_s), 5.0 * e.rate_sigma_rad_per_s);
}

}  // namespace r2d::test_support
