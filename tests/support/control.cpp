#include "support/control.hpp"

#include "r2d/sim/control_client.hpp"

#include <sstream>
#include <stdexcept>

namespace r2d::test_support {

std::string control_request(const std::string& socket_path, std::string_view request, int timeout_ms) {
    std::ostringstream reply;
    std::ostringstream problem;
    const auto result = r2d::sim::send_control_request(socket_path, request, reply, problem, timeout_ms);
    std::string line = reply.str();
    // The client prints the reply line only when one arrived: an "error:" reply is an answer,
    // an empty output is a failure to talk to the simulator at all.
    if (line.empty() || result == r2d::sim::ControlExit::usage) {
        std::string why = problem.str();
        while (!why.empty() && why.back() == '\n') why.pop_back();
        throw std::runtime_error("control request '" + std::string(request) + "' to " + socket_path +
                                 " got no reply: " + why);
    }
    if (line.back() == '\n') line.pop_back();
    return line;
}

nlohmann::json control_stats(const std::string& socket_path, int timeout_ms) {
    const std::string reply = control_request(socket_path, "stats", timeout_ms);
    if (reply.rfind("ok ", 0) != 0) throw std::runtime_error("stats failed: " + reply);
    return nlohmann::json::parse(reply.substr(3));
}

}  // namespace r2d::test_support
