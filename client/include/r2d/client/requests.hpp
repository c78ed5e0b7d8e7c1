// The requests a client sends (docs/protocol.md, "Requests"): typed, with the one parser and
// validator that the daemon's server runs, and the serialiser that clients use. Every request
// is one JSON object on one line with a "class"; an optional "id" (integer or string of at most
// 64 characters) is echoed in the reply or ERROR.
#pragma once

#include "r2d/client/protocol.hpp"
#include "r2d/common/result.hpp"

#include <nlohmann/json.hpp>

#include <optional>
#include <string>
#include <string_view>
#include <variant>

namespace r2d::client {

struct VersionRequest {};
struct DevicesRequest {};
struct StatusRequest {};
struct ConfigRequest {};

/// Replaces the client's subscriptions. "enable": false (or no stream named) stops them all.
struct WatchRequest {
    bool enable = true;
    bool scans = false;     ///< a CLOUD per scan
    bool sweeps = false;    ///< a CLOUD per half sweep
    bool status = false;    ///< STATUS objects as the daemon publishes them
    bool events = false;    ///< CALIBRATE progress and results, BIAS decisions, DEVICE changes
    FieldSet fields = FieldSet::all();  ///< the point fields of the clouds
};

enum class Mode : std::uint8_t { idle, capture, calibrate };
[[nodiscard]] std::string_view to_string(Mode m) noexcept;

/// Changes the operating mode, the pan speed, or both (at least one).
struct ModeRequest {
    std::optional<Mode> mode;
    std::optional<double> speed_deg_s;  ///< continuous pan speed, (0, 100]
};

enum class CalibrateAction : std::uint8_t { start, cancel, query };
[[nodiscard]] std::string_view to_string(CalibrateAction a) noexcept;

struct CalibrateRequest {
    CalibrateAction action = CalibrateAction::query;
    std::optional<int> sweeps;  ///< start only: 360° sweeps to record, 1..100
};

enum class PtuAction : std::uint8_t { go_to, halt };
[[nodiscard]] std::string_view to_string(PtuAction a) noexcept;  ///< "goto", "halt"

struct PtuRequest {
    PtuAction action = PtuAction::halt;
    std::optional<double> pan_deg;      ///< goto: [-180, 180]
    std::optional<double> tilt_deg;     ///< goto: [-90, 90]
    std::optional<double> speed_deg_s;  ///< goto: (0, 100]
};

using Request = std::variant<VersionRequest, DevicesRequest, StatusRequest, ConfigRequest, WatchRequest, ModeRequest,
                             CalibrateRequest, PtuRequest>;

/// The class name of a request ("VERSION", "WATCH", ...).
[[nodiscard]] std::string_view request_class(const Request& r) noexcept;

struct ParsedRequest {
    Request request;
    std::optional<nlohmann::json> id;  ///< the request's "id", echoed in the answer
};

/// Why a request was refused: what the ERROR object carries.
struct RequestError {
    std::string request_class;  ///< "" when the class itself is missing or unknown
    std::string field;          ///< the offending key ("" for the line as a whole)
    std::string reason;
    std::optional<nlohmann::json> id;
};

/// Parses and validates one request line: JSON syntax, an object, a known "class", no unknown
/// keys, every value of the right type and in range. Never throws.
[[nodiscard]] Expected<ParsedRequest, RequestError> parse_request(std::string_view line) noexcept;

/// The request as a JSON object, ready for dump_line (which parse_request accepts back).
[[nodiscard]] nlohmann::json to_json(const Request& r, const std::optional<nlohmann::json>& id = std::nullopt);

/// The ERROR object for a refused request.
[[nodiscard]] nlohmann::json error_json(const RequestError& e);

}  // namespace r2d::client
