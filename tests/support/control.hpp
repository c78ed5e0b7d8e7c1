// Control requests to a running r2dsim through the simulator's own client
// (r2d::sim::send_control_request, the code behind `r2dsim ctl`).
#pragma once

#include <nlohmann/json.hpp>

#include <string>
#include <string_view>

namespace r2d::test_support {

/// Sends one request line to the control socket at `socket_path` and returns the reply line
/// without its LF: "ok ..." or "error: ...". Throws std::runtime_error with the client's
/// explanation when there is no reply (no socket, refused connection, timeout) or when the
/// request itself is unusable (empty, several lines, too long).
std::string control_request(const std::string& socket_path, std::string_view request, int timeout_ms = 5000);

/// The `stats` reply as JSON. Throws std::runtime_error unless the reply is "ok {...}".
nlohmann::json control_stats(const std::string& socket_path, int timeout_ms = 5000);

}  // namespace r2d::test_support
