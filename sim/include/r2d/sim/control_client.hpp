// The client side of the r2dsim control protocol, for `r2dsim ctl SOCKET REQUEST...`: one
// request line out, one reply line back, no socat needed.
#pragma once

#include <ostream>
#include <string>
#include <string_view>

namespace r2d::sim {

/// Exit codes of the control client.
enum class ControlExit : int {
    ok = 0,      ///< the reply starts with "ok"
    failed = 1,  ///< the reply starts with "error:", or no connection / no reply
    usage = 2,   ///< the request itself is unusable (empty, several lines, too long)
};

/// Connects to the control socket at `socket_path`, sends `request` and one LF, waits up to
/// `timeout_ms` for the reply line and writes it (with LF) to `out`. Failures to connect, to
/// send or to get a reply are explained on `err`, prefixed "r2dsim ctl: ". Never throws.
[[nodiscard]] ControlExit send_control_request(const std::string& socket_path, std::string_view request,
                                               std::ostream& out, std::ostream& err, int timeout_ms = 5000);

}  // namespace r2d::sim
