// The protocol's objects beside docs/protocol.md: every member the document lists for DEVICES,
// STATUS, the answers and the events is present in what the builders make, with the document's
// units (degrees on the wire, radians inside), and members the document ties to a condition
// ("reason" only for an incomplete sweep) appear only under it. Each table row is a builder's
// output, the class it must carry and the members the document names.
#include "r2d/calib/json.hpp"
#include "r2d/daemon/protocol_objects.hpp"

#include <catch2/catch.hpp>

#include <numbers>
#include <string>
#include <vector>

using namespace r2d;
using namespace r2d::daemon;
using nlohmann::json;

namespace {

constexpr double kDeg = std::numbers::pi / 180.0;

struct Row {
    std::string what;
    json object;
    std::string klass;                 ///< "" for an answer (the server adds its class)
    std::vector<std::string> members;  ///< what docs/protocol.md lists
    std::vector<std::string> absent;   ///< what it must not carry here
};

utm30lx::Status lidar_status() {
    utm30lx::Status s;
    s.state = utm30lx::State::streaming;
    s.identity.model = "UTM-30LX";
    s.identity.firmware = "1.20";
    s.identity.serial = "H1234567";
    s.counters.scans_ok = 51234;
    s.counters.reconnects = 1;
    return s;
}

ptu_d48e::Status ptu_status(bool unit_valid) {
    ptu_d48e::Status s;
    s.state = ptu_d48e::State::ready;
    s.unit_valid = unit_valid;
    s.unit.pan_resolution_arcsec = 23.142857;
    s.unit.tilt_resolution_arcsec = 11.571429;
    s.unit.tilt_min = -4096;
    s.unit.tilt_max = 2696;
    s.counters.pan_limit_events = 2;
    s.counters.tilt_limit_events = 1;
    return s;
}

calib::CalibrationResult result(bool ok) {
    calib::CalibrationResult r = calib::make_result("joint", calib::RigInstallation{});
    r.ok = ok;
    r.failure = ok ? "" : "too few valid rays";
    r.installation.alpha_rad = 3.75 * kDeg;
    r.seconds = 12.5;
    return r;
}

BiasDecision decision() {
    BiasDecision d;
    d.verdict = BiasVerdict::rate_limited;
    d.reason = "rate-limited: applied 0.1° of 0.5°";
    d.alpha_before_rad = 3.0 * kDeg;
    d.alpha_rad = 3.1 * kDeg;
    d.alpha_measured_rad = 3.5 * kDeg;
    d.alpha_measured_sigma_rad = 0.01 * kDeg;
    d.threshold_rad = 0.05 * kDeg;
    d.filter_step = BiasFilterUpdate{BiasFilterStep::changed, 3.0 * kDeg, 50.0, 0.03 * kDeg};
    d.filter.initialised = true;
    d.filter.alpha_rad = 3.5 * kDeg;
    d.filter.alpha_sigma_rad = 0.007 * kDeg;
    d.filter.rate_rad_per_s = 0.01 * kDeg / 3600.0;
    d.filter.sweeps_fused = 2;
    d.filter.last_change = BiasChangeRecord{BiasChangeKind::confirmed, 5, 3.0 * kDeg, 3.5 * kDeg};
    return d;
}

SweepInfo sweep(bool complete) {
    SweepInfo i;
    i.id = 7;
    i.complete = complete;
    i.scan_count = 720;
    if (!complete) i.incomplete_reason = "interrupted: LIDAR backoff";
    return i;
}

protocol::StatusInputs status_inputs() {
    protocol::StatusInputs in;
    in.mode = "capture";
    in.devices = protocol::devices(protocol::lidar_device("/dev/r2dlidard/lidar", lidar_status(), 40.0),
                                   protocol::ptu_device("/dev/r2dlidard/ptu", std::nullopt, std::nullopt));
    in.scheduler = "capture continuous";
    in.capture = CaptureCounters{};
    in.sweep = SweepProgress{3, SweepHalf::followed, 400, 200.0 * kDeg};
    in.calibration.calibrated = true;
    in.calibration.installation.alpha_rad = 3.751 * kDeg;
    in.run = protocol::CalibrationRunStatus{false, 1, 2};
    in.bias = protocol::BiasStatus{5, decision()};
    in.bias_filter = decision().filter;
    in.clients = 2;
    in.frames_dropped = 12;
    return in;
}

std::vector<Row> rows() {
    const json metrics = {{"planes", json::array()}};
    return {
        {"DEVICES lidar", protocol::lidar_device("/dev/r2dlidard/lidar", lidar_status(), 40.0), "",
         {"name", "device", "path", "state", "model", "firmware", "serial", "scan_rate_hz", "counters"}, {}},
        {"DEVICES lidar without a driver", protocol::lidar_device("/dev/r2dlidard/lidar", std::nullopt, 0.0), "",
         {"name", "device", "path"}, {"state", "counters"}},
        {"DEVICES ptu", protocol::ptu_device("/dev/r2dlidard/ptu", ptu_status(true), std::nullopt), "",
         {"name", "device", "path", "state", "model", "firmware", "counters", "unit"}, {"pan"}},
        {"DEVICES ptu, unit unknown", protocol::ptu_device("/dev/r2dlidard/ptu", ptu_status(false), std::nullopt), "",
         {"name", "device", "state", "model"}, {"unit"}},
        {"STATUS", protocol::status(status_inputs()), "",
         {"mode", "devices", "calibration", "clients", "frames_dropped", "scheduler", "capture", "sweep", "bias",
          "bias_filter", "worker"},
         {"client", "server", "usb_hotplug"}},
        {"VERSION", protocol::version("0.1.0"), "", {"release"}, {}},
        {"MODE", protocol::mode_answer("capture", 20.0), "", {"mode", "speed_deg_s"}, {}},
        {"CALIBRATE started", protocol::calibrate_started(2), "", {"state", "sweeps"}, {}},
        {"CALIBRATE cancelled", protocol::calibrate_cancelled(), "", {"state"}, {}},
        {"CALIBRATE query, idle", protocol::calibrate_query({}), "", {"state", "stage", "sweep", "of", "progress"},
         {"last"}},
        {"CALIBRATE query with a last run",
         protocol::calibrate_query({true, false, 1, 2, 0.33, protocol::calibration_record(result(true), metrics)}), "",
         {"state", "stage", "sweep", "of", "progress", "last"}, {}},
        {"PTU goto", protocol::ptu_goto(90.0, -3.75), "", {"action", "pan_deg", "tilt_deg"}, {}},
        {"PTU goto, pan only", protocol::ptu_goto(90.0, std::nullopt), "", {"action", "pan_deg"}, {"tilt_deg"}},
        {"PTU halt", protocol::ptu_halted("idle"), "", {"action", "mode"}, {}},
        {"CALIBRATE progress event", protocol::calibrate_progress("sweep", {7}, 2, 0.25, "joint"), "CALIBRATE",
         {"state", "stage", "sweep", "of", "sweep_ids", "progress", "pipeline"}, {}},
        {"CALIBRATE result event", protocol::calibrate_result(result(true), metrics, {7, 8}), "CALIBRATE",
         {"state", "accepted", "sweep_ids", "pipeline", "seconds", "alpha_deg", "parameters", "covariance", "installation",
          "metrics"},
         {}},
        {"CALIBRATE failed event", protocol::calibrate_failed("too few valid rays"), "CALIBRATE",
         {"state", "accepted", "reason"}, {}},
        {"CALIBRATE cancelled event", protocol::calibrate_cancelled_event("request"), "CALIBRATE", {"state", "reason"},
         {}},
        {"BIAS event", protocol::bias_event(5, decision(), -3.0 * kDeg, 0.02 * kDeg), "BIAS",
         {"sweep", "accepted", "changed", "verdict", "reason", "alpha_deg", "alpha_before_deg", "measured_deg",
          "measured_sigma_deg", "threshold_deg", "tilt_deg", "front_minus_followed_deg", "filter", "step",
          "predicted_deg", "innovation_sigma"},
         {}},
        {"BIAS filter", protocol::bias_filter(decision().filter), "",
         {"initialised", "alpha_deg", "sigma_deg", "rate_deg_per_hour", "rate_sigma_deg_per_hour", "sweeps_fused",
          "innovation_rms", "cusum_up", "cusum_down", "candidate_held", "last_change"},
         {}},
        {"BIAS filter, no change yet", protocol::bias_filter(BiasFilterState{}), "", {"initialised", "alpha_deg"},
         {"last_change"}},
        {"DEVICE state event", protocol::device_state("lidar", "backoff", "timeout"), "DEVICE",
         {"device", "state", "reason"}, {"error"}},
        {"DEVICE error event", protocol::device_error("ptu", "pan axis hit a limit"), "DEVICE", {"device", "error"},
         {"state"}},
        {"SWEEP complete", protocol::sweep_event(sweep(true)), "SWEEP", {"sweep", "complete", "scans"}, {"reason"}},
        {"SWEEP incomplete", protocol::sweep_event(sweep(false)), "SWEEP", {"sweep", "complete", "scans", "reason"},
         {}},
    };
}

}  // namespace

TEST_CASE("every member docs/protocol.md lists is in the object the daemon builds", "[protocol]") {
    for (const Row& row : rows()) {
        INFO(row.what << ": " << row.object.dump());
        REQUIRE(row.object.is_object());
        if (row.klass.empty())
            CHECK_FALSE(row.object.contains("class"));
        else
            CHECK(row.object.value("class", "") == row.klass);
        for (const std::string& m : row.members) {
            INFO("member " << m);
            CHECK(row.object.contains(m));
        }
        for (const std::string& m : row.absent) {
            INFO("member " << m << " must be absent");
            CHECK_FALSE(row.object.contains(m));
        }
    }
}

TEST_CASE("values go on the wire in the document's units and words", "[protocol]") {
    const json bias = protocol::bias_event(5, decision(), -3.0 * kDeg, 0.02 * kDeg);
    CHECK(bias["sweep"] == 5);
    CHECK(bias["accepted"] == true);
    CHECK(bias["changed"] == true);
    CHECK(bias["verdict"] == "rate_limited");
    CHECK(bias["alpha_deg"].get<double>() == Approx(3.1));
    CHECK(bias["alpha_before_deg"].get<double>() == Approx(3.0));
    CHECK(bias["measured_deg"].get<double>() == Approx(3.5));
    CHECK(bias["tilt_deg"].get<double>() == Approx(-3.0));
    CHECK(bias["front_minus_followed_deg"].get<double>() == Approx(0.02));
    CHECK(bias["step"] == "changed");
    CHECK(bias["innovation_sigma"].get<double>() == Approx(50.0));
    CHECK(bias["predicted_deg"].get<double>() == Approx(3.0));
    CHECK(bias["filter"]["sigma_deg"].get<double>() == Approx(0.007));
    CHECK(bias["filter"]["rate_deg_per_hour"].get<double>() == Approx(0.01));
    CHECK(bias["filter"]["last_change"]["kind"] == "confirmed");
    CHECK(bias["filter"]["last_change"]["sweep"] == 5);
    CHECK(bias["filter"]["last_change"]["from_deg"].get<double>() == Approx(3.0));
    CHECK(bias["filter"]["last_change"]["to_deg"].get<double>() == Approx(3.5));

    const json status = protocol::status(status_inputs());
    CHECK(status["calibration"]["calibrated"] == true);
    CHECK(status["calibration"]["alpha_deg"].get<double>() == Approx(3.751));
    CHECK(status["calibration"]["time"].is_null());  // never calibrated at a time: left out by the server
    CHECK(status["calibration"]["run"] == json{{"state", "collecting"}, {"sweeps_done", 1}, {"sweeps_wanted", 2}});
    CHECK(status["sweep"]["half"] == "followed");
    CHECK(status["sweep"]["travel_deg"].get<double>() == Approx(200.0));
    CHECK(status["devices"].size() == 2);
    CHECK(status["devices"][0]["scan_rate_hz"] == 40.0);
    CHECK(status["bias"]["measured_deg"].get<double>() == Approx(3.5));

    const json ptu = protocol::ptu_device("p", ptu_status(true), ptu_d48e::PanEstimate{});
    CHECK(ptu["counters"]["limit_events"] == 3);  // pan and tilt limit events together
    CHECK(ptu.contains("pan"));
    CHECK(ptu["model"] == "PTU-D48E");

    const json result = protocol::calibrate_result(::result(true), json::object(), {7, 8});
    CHECK(result["sweep_ids"] == json::array({7, 8}));
    CHECK(result["accepted"] == true);
    CHECK(result["alpha_deg"].get<double>() == Approx(3.75));
    for (const calib::Param p : calib::kAllParams) {
        // "every parameter by name: unit, value, sigma, value_si, sigma_si, estimated, observable"
        const std::string name(calib::name(p));
        INFO(name);
        REQUIRE(result["parameters"].contains(name));
        for (const char* m : {"unit", "value", "sigma", "value_si", "sigma_si", "estimated", "observable"})
            CHECK(result["parameters"][name].contains(m));
    }
    CHECK(result["covariance"].contains("params"));
    CHECK(result["covariance"].contains("matrix_si"));
    CHECK(result["installation"] == calib::installation_json(::result(true).installation));
}

TEST_CASE("a failed run's record carries its failure, an accepted one its metrics", "[protocol]") {
    const json metrics = {{"planes", json::array()}};
    const json failed = protocol::calibration_record(result(false), metrics);
    CHECK(failed["ok"] == false);
    CHECK(failed["failure"] == "too few valid rays");
    CHECK_FALSE(failed.contains("metrics"));
    const json ok = protocol::calibration_record(result(true), metrics);
    CHECK(ok["ok"] == true);
    CHECK(ok["metrics"] == metrics);
    CHECK_FALSE(ok.contains("failure"));
    for (const char* m : {"pipeline", "seconds", "params", "covariance"}) CHECK(ok.contains(m));
}

TEST_CASE("CALIBRATE query says idle, sweep or solving", "[protocol]") {
    CHECK(protocol::calibrate_query({})["state"] == "idle");
    CHECK(protocol::calibrate_query({})["stage"] == "");
    CHECK(protocol::calibrate_query({true, false, 1, 2, 0.33, nullptr})["stage"] == "sweep");
    CHECK(protocol::calibrate_query({true, true, 0, 2, 0.66, nullptr})["stage"] == "solving");
    CHECK(protocol::calibrate_query({true, true, 0, 2, 0.66, nullptr})["state"] == "running");
}
