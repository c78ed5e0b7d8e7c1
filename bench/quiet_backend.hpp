// A control backend that answers everything with empty objects: for benchmarks of the control
// server's stream, where only the clouds matter.
#pragma once

#include "r2d/daemon/control_server.hpp"

namespace r2d::bench {

struct QuietBackend : daemon::ControlBackend {
    nlohmann::json version() override { return {{"release", "bench"}}; }
    nlohmann::json status() override { return nlohmann::json::object(); }
    nlohmann::json devices() override { return nlohmann::json::array(); }
    nlohmann::json config() override { return nlohmann::json::object(); }
    daemon::Reply mode(const daemon::ModeRequest&) override { return nlohmann::json::object(); }
    daemon::Reply calibrate(const daemon::CalibrateRequest&) override { return nlohmann::json::object(); }
    daemon::Reply ptu(const daemon::PtuRequest&) override { return nlohmann::json::object(); }
};

}  // namespace r2d::bench
