// The persisted calibration state: a round trip keeps every value, the α history is bounded to
// the newest entries, and every kind of bad file (missing, garbage, truncated, wrong types, NaN,
// a future version, empty, a directory in its place, unreadable) gives the defaults with a
// message naming the problem, the bad file kept aside, and never a crash.
#include "daemon_test_util.hpp"
#include "r2d/calib/json.hpp"
#include "r2d/common/log.hpp"
#include "r2d/daemon/state_store.hpp"

#include <catch2/catch.hpp>

#include <cmath>
#include <limits>
#include <numbers>

using nlohmann::json;
using r2d::calib::Param;
using r2d::daemon::AlphaRecord;
using r2d::daemon::CalibrationState;
using r2d::daemon::iso8601_utc;
using r2d::daemon::OnlineAlphaState;
using r2d::daemon::state_from_text;
using r2d::daemon::StateStore;
using r2d::test::list_dir;
using r2d::test::read_file;
using r2d::test::TempDir;
using r2d::test::write_plain_file;

namespace {

constexpr double kDeg = std::numbers::pi / 180.0;
constexpr std::int64_t kNow = 1'797'424'496'123'456'789;  // 2026-12-16T12:34:56.123456789Z

/// A state with every field away from its default.
CalibrationState sample_state() {
    CalibrationState s;
    s.installation.alpha_rad = 3.75 * kDeg;
    s.installation.gamma_rad = -0.2 * kDeg;
    s.installation.psi_rad = 0.01;
    s.installation.t_m = {0.004, -0.003, 0.05};
    s.installation.range_offset_m = 0.008;
    s.installation.latency_s = 0.0012;
    s.installation.tilt_lever_arm_m = {0.0, 0.001, 0.05};
    s.installation.tilt_zero_error_rad = 0.1 * kDeg;
    s.installation.tilt_axis = {0.0, -1.0, 0.0};
    s.covariance_params = {Param::alpha, Param::tx, Param::drho};
    s.covariance.resize(3, 3);
    s.covariance << 1e-8, 2e-9, 0.0, 2e-9, 4e-8, 1e-10, 0.0, 1e-10, 9e-8;
    s.unix_ns = kNow - 1'000'000'000;
    s.pipeline = "paper";
    s.quality = {{"ceiling_rms_mm", 1.25}, {"planes", 5}, {"has_ceiling", true}};
    for (int i = 0; i < 5; ++i) {
        AlphaRecord a;
        a.unix_ns = kNow - (5 - i) * 18'000'000'000LL;
        a.sweep_id = 40 + static_cast<std::uint64_t>(i);
        a.alpha_rad = (3.75 + 0.001 * i) * kDeg;
        a.sigma_rad = 0.002 * kDeg;
        a.accepted = i != 2;
        a.reason = i == 2 ? "validation on scan_followed failed" : "accepted";
        s.alpha_history.push_back(a);
    }
    AlphaRecord none;  // a sweep without a ceiling: no estimate at all
    none.unix_ns = kNow - 1;
    none.alpha_rad = std::numeric_limits<double>::quiet_NaN();
    none.sigma_rad = std::numeric_limits<double>::quiet_NaN();
    none.accepted = false;
    none.reason = "no ceiling";
    s.alpha_history.push_back(none);
    OnlineAlphaState online;
    online.unix_ns = kNow - 2;
    online.alpha_rad = 3.7512 * kDeg;
    online.sigma_rad = 0.0004 * kDeg;
    online.rate_rad_per_s = 0.01 * kDeg / 3600.0;
    online.sweeps_fused = 57;
    online.last_change_kind = "confirmed";
    online.last_change_sweep = 40;
    online.last_change_unix_ns = kNow - 1000;
    online.last_change_from_rad = 3.7 * kDeg;
    online.last_change_to_rad = 3.75 * kDeg;
    s.online_alpha = online;
    return s;
}

void check_same(const CalibrationState& a, const CalibrationState& b) {
    CHECK(a.installation.alpha_rad == b.installation.alpha_rad);
    CHECK(a.installation.gamma_rad == b.installation.gamma_rad);
    CHECK(a.installation.psi_rad == b.installation.psi_rad);
    CHECK(a.installation.t_m == b.installation.t_m);
    CHECK(a.installation.range_offset_m == b.installation.range_offset_m);
    CHECK(a.installation.latency_s == b.installation.latency_s);
    CHECK(a.installation.tilt_lever_arm_m == b.installation.tilt_lever_arm_m);
    CHECK(a.installation.tilt_zero_error_rad == b.installation.tilt_zero_error_rad);
    CHECK(a.installation.tilt_axis == b.installation.tilt_axis);
    CHECK(a.covariance_params == b.covariance_params);
    CHECK(a.covariance == b.covariance);
    CHECK(a.unix_ns == b.unix_ns);
    CHECK(a.pipeline == b.pipeline);
    CHECK(a.quality == b.quality);
    REQUIRE(a.alpha_history.size() == b.alpha_history.size());
    for (std::size_t i = 0; i < a.alpha_history.size(); ++i) {
        const AlphaRecord& x = a.alpha_history[i];
        const AlphaRecord& y = b.alpha_history[i];
        CHECK(x.unix_ns == y.unix_ns);
        CHECK(x.sweep_id == y.sweep_id);
        CHECK((x.alpha_rad == y.alpha_rad || (std::isnan(x.alpha_rad) && std::isnan(y.alpha_rad))));
        CHECK((x.sigma_rad == y.sigma_rad || (std::isnan(x.sigma_rad) && std::isnan(y.sigma_rad))));
        CHECK(x.accepted == y.accepted);
        CHECK(x.reason == y.reason);
    }
    REQUIRE(a.online_alpha.has_value() == b.online_alpha.has_value());
    if (a.online_alpha) {
        const OnlineAlphaState& x = *a.online_alpha;
        const OnlineAlphaState& y = *b.online_alpha;
        CHECK(x.unix_ns == y.unix_ns);
        CHECK(x.alpha_rad == y.alpha_rad);
        CHECK(x.sigma_rad == y.sigma_rad);
        CHECK(x.rate_rad_per_s == y.rate_rad_per_s);
        CHECK(x.sweeps_fused == y.sweeps_fused);
        CHECK(x.last_change_kind == y.last_change_kind);
        CHECK(x.last_change_sweep == y.last_change_sweep);
        CHECK(x.last_change_unix_ns == y.last_change_unix_ns);
        CHECK(x.last_change_from_rad == y.last_change_from_rad);
        CHECK(x.last_change_to_rad == y.last_change_to_rad);
    }
}

StateStore::Options options_in(const TempDir& dir) {
    StateStore::Options o;
    o.directory = dir.path();
    o.defaults.installation.alpha_rad = 1.5 * kDeg;  // recognisable defaults
    o.defaults.pipeline = "";
    return o;
}

/// The saved JSON of sample_state(), for tests that spoil one part of it.
json sample_json() {
    auto j = r2d::daemon::state_to_json(sample_state(), kNow);
    REQUIRE(j);
    return *j;
}

}  // namespace

TEST_CASE("iso8601_utc formats unix nanoseconds as UTC", "[state]") {
    CHECK(iso8601_utc(0) == "1970-01-01T00:00:00.000000000Z");
    CHECK(iso8601_utc(kNow) == "2026-12-16T12:34:56.123456789Z");
    CHECK(iso8601_utc(-1) == "1969-12-31T23:59:59.999999999Z");
}

TEST_CASE("StateStore: save then load gives back every value", "[state]") {
    TempDir dir;
    const StateStore store(options_in(dir));
    const CalibrationState saved = sample_state();
    REQUIRE_FALSE(store.save(saved, kNow));
    CHECK(list_dir(dir.path()) == std::set<std::string>{"state.json"});

    const json j = json::parse(read_file(store.path()));
    CHECK(j["format"] == "r2dlidard-state");
    CHECK(j["version"] == 1);
    CHECK(j["saved"]["time"] == "2026-12-16T12:34:56.123456789Z");
    CHECK(j["saved"]["unix_ns"] == kNow);
    CHECK(j["calibration"]["time"] == iso8601_utc(saved.unix_ns));
    CHECK(j["calibration"]["covariance"]["params"] == json::array({"alpha", "tx", "drho"}));
    // One installation schema: the same object r2dcalib writes.
    CHECK(j["calibration"]["installation"] == r2d::calib::installation_json(saved.installation));
    CHECK(j["alpha_history"].back()["alpha_rad"].is_null());
    CHECK(j["online_alpha"]["last_change"]["kind"] == "confirmed");
    CHECK(j["online_alpha"]["sweeps_fused"] == 57);

    r2d::log::Capture capture;
    const StateStore::Loaded loaded = store.load(kNow);
    CHECK(loaded.source == StateStore::Source::file);
    CHECK(loaded.message.empty());
    CHECK_FALSE(loaded.moved_aside);
    CHECK(loaded.state.calibrated());
    check_same(loaded.state, saved);
    CHECK(capture.count("", r2d::log::Level::warn) == 0);
}

TEST_CASE("StateStore: record_calibration takes a pipeline's result", "[state]") {
    r2d::calib::RigInstallation rig;
    rig.alpha_rad = 3.7 * kDeg;
    auto result = r2d::calib::make_result("joint", rig);
    result.covariance_params = {Param::alpha, Param::gamma};
    result.covariance = Eigen::Matrix2d{{1e-8, 0.0}, {0.0, 2e-8}};
    CalibrationState s = sample_state();
    const std::size_t history = s.alpha_history.size();
    r2d::daemon::record_calibration(s, result, kNow, {{"rms_mm", 2.0}});
    CHECK(s.installation.alpha_rad == rig.alpha_rad);
    CHECK(s.pipeline == "joint");
    CHECK(s.unix_ns == kNow);
    CHECK(s.covariance_params == std::vector<Param>{Param::alpha, Param::gamma});
    CHECK(s.quality["rms_mm"] == 2.0);
    CHECK(s.alpha_history.size() == history);
    r2d::daemon::record_calibration(s, result, kNow, json::array({1, 2}));
    CHECK(s.quality == json::object());
}

TEST_CASE("StateStore: the alpha history keeps the newest N entries", "[state]") {
    TempDir dir;
    auto options = options_in(dir);
    options.alpha_history_limit = 3;
    const StateStore store(options);
    CalibrationState s;
    for (int i = 0; i < 10; ++i) store.append_alpha(s, AlphaRecord{i, 0.001 * i, 1e-5, true, "ok"});
    REQUIRE(s.alpha_history.size() == 3);
    CHECK(s.alpha_history.front().unix_ns == 7);
    CHECK(s.alpha_history.back().unix_ns == 9);

    SECTION("a file saved with a larger limit loads its newest entries") {
        StateStore::Options wide = options;
        wide.alpha_history_limit = 1000;
        CalibrationState big;
        for (int i = 0; i < 20; ++i) r2d::daemon::append_alpha(big, AlphaRecord{i, 0.0, 1e-5, false, "r"}, 1000);
        REQUIRE_FALSE(StateStore(wide).save(big, kNow));
        const auto loaded = store.load(kNow);
        REQUIRE(loaded.source == StateStore::Source::file);
        REQUIRE(loaded.state.alpha_history.size() == 3);
        CHECK(loaded.state.alpha_history.front().unix_ns == 17);
        CHECK(loaded.state.alpha_history.back().unix_ns == 19);
    }
    SECTION("save trims a longer history") {
        CalibrationState big;
        for (int i = 0; i < 20; ++i) r2d::daemon::append_alpha(big, AlphaRecord{i, 0.0, 1e-5, false, "r"}, 1000);
        REQUIRE_FALSE(store.save(big, kNow));
        const json j = json::parse(read_file(store.path()));
        REQUIRE(j["alpha_history"].size() == 3);
        CHECK(j["alpha_history"][0]["unix_ns"] == 17);
    }
    SECTION("the default limit is 1000") {
        StateStore::Options defaults;
        defaults.directory = dir.path();
        CHECK(StateStore(defaults).alpha_history_limit() == 1000);
        CalibrationState many;
        for (int i = 0; i < 1005; ++i) r2d::daemon::append_alpha(many, AlphaRecord{i, 0.0, 0.0, false, ""}, 1000);
        CHECK(many.alpha_history.size() == 1000);
        CHECK(many.alpha_history.front().unix_ns == 5);
    }
}

TEST_CASE("StateStore: a missing file means the defaults and an info message", "[state]") {
    TempDir dir;
    const StateStore store(options_in(dir));
    r2d::log::Capture capture;
    const auto loaded = store.load(kNow);
    CHECK(loaded.source == StateStore::Source::missing);
    CHECK(loaded.state.installation.alpha_rad == 1.5 * kDeg);
    CHECK_FALSE(loaded.state.calibrated());
    CHECK_THAT(loaded.message, Catch::Contains(store.path().string()));
    CHECK(capture.count("no state file", r2d::log::Level::info) == 1);
    CHECK(capture.count("", r2d::log::Level::warn) == 0);
    CHECK(list_dir(dir.path()).empty());
}

TEST_CASE("StateStore: every kind of corrupt file gives the defaults, a warning naming the problem, and is kept aside",
          "[state]") {
    struct Case {
        const char* name;
        std::function<std::string()> bytes;
        const char* problem;  ///< expected in the message
    };
    const auto spoiled = [](const std::function<void(json&)>& spoil) {
        return [spoil]() {
            json j = sample_json();
            spoil(j);
            return j.dump();
        };
    };
    const std::vector<Case> cases = {
        {"garbage bytes", [] { return std::string("\x89PNG\r\n\x1a\n\x00\x01\xff garbage", 20); }, "not valid JSON"},
        {"truncated JSON", [] { const std::string s = sample_json().dump(2); return s.substr(0, s.size() / 2); },
         "not valid JSON"},
        {"an empty file", [] { return std::string(); }, "it is empty"},
        {"white space only", [] { return std::string("\n  \n"); }, "only white space"},
        {"NaN literal", [] {
             std::string s = sample_json().dump();
             const std::string key = "\"alpha_rad\":";
             const auto at = s.find(key);
             const auto end = s.find_first_of(",}", at);
             return s.substr(0, at + key.size()) + "NaN" + s.substr(end);
         }, "not valid JSON"},
        {"null where a number belongs (NaN as nlohmann writes it)",
         spoiled([](json& j) { j["calibration"]["installation"]["gamma_rad"] = nullptr; }), "gamma_rad is not a finite number"},
        {"a string where a number belongs",
         spoiled([](json& j) { j["calibration"]["unix_ns"] = "yesterday"; }), "calibration.unix_ns is not an integer"},
        {"a number where a string belongs",
         spoiled([](json& j) { j["calibration"]["pipeline"] = 3; }), "calibration.pipeline is not a string"},
        {"an array of the wrong length",
         spoiled([](json& j) { j["calibration"]["installation"]["t_m"] = json::array({1.0, 2.0}); }), "t_m is not an array of 3"},
        {"a number beyond double's range",
         [] {
             std::string s = sample_json().dump();
             const std::string key = "\"latency_s\":";
             const auto at = s.find(key);
             const auto end = s.find_first_of(",}", at);
             return s.substr(0, at + key.size()) + "1e999" + s.substr(end);
         }, "number overflow"},
        {"a zero tilt axis",
         spoiled([](json& j) { j["calibration"]["installation"]["tilt_axis"] = json::array({0, 0, 0}); }), "tilt_axis is zero"},
        {"a missing installation key",
         spoiled([](json& j) { j["calibration"]["installation"].erase("psi_rad"); }), "missing \"psi_rad\""},
        {"an unknown key",
         spoiled([](json& j) { j["calibration"]["colour"] = "blue"; }), "unknown key \"colour\""},
        {"a covariance of the wrong shape",
         spoiled([](json& j) { j["calibration"]["covariance"]["matrix"].erase(0); }), "matrix is not an array of 3 rows"},
        {"an unknown covariance parameter",
         spoiled([](json& j) { j["calibration"]["covariance"]["params"][1] = "zeta"; }), "unknown parameter \"zeta\""},
        {"a repeated covariance parameter",
         spoiled([](json& j) { j["calibration"]["covariance"]["params"][1] = "alpha"; }), "\"alpha\" twice"},
        {"an accepted alpha without a value",
         spoiled([](json& j) { j["alpha_history"][0]["alpha_rad"] = nullptr; }), "alpha_history[0]: accepted without a value"},
        {"a history entry of the wrong type",
         spoiled([](json& j) { j["alpha_history"][3]["accepted"] = "yes"; }), "alpha_history[3].accepted is not true or false"},
        {"a history entry's sweep not an integer",
         spoiled([](json& j) { j["alpha_history"][1]["sweep"] = 4.5; }), "alpha_history[1].sweep is not an integer"},
        {"a negative sweep id",
         spoiled([](json& j) { j["alpha_history"][1]["sweep"] = -3; }), "alpha_history[1].sweep is negative"},
        {"an online alpha with a sigma of 0",
         spoiled([](json& j) { j["online_alpha"]["sigma_rad"] = 0.0; }), "online_alpha.sigma_rad is not positive"},
        {"an online alpha's change of an unknown kind",
         spoiled([](json& j) { j["online_alpha"]["last_change"]["kind"] = "guess"; }),
         "online_alpha.last_change.kind is not confirmed, cusum or calibration"},
        {"an online alpha with an unknown key",
         spoiled([](json& j) { j["online_alpha"]["gain"] = 0.5; }), "unknown key \"gain\""},
        {"an online alpha without its sweeps",
         spoiled([](json& j) { j["online_alpha"].erase("sweeps_fused"); }), "missing \"sweeps_fused\""},
        {"quality not an object",
         spoiled([](json& j) { j["calibration"]["quality"] = json::array(); }), "calibration.quality is not an object"},
        {"a future version", spoiled([](json& j) { j["version"] = 2; }), "version 2 is newer than this daemon reads (1)"},
        {"an old version", spoiled([](json& j) { j["version"] = 0; }), "version 0 is not supported"},
        {"another program's JSON", [] { return std::string(R"({"installation": {"alpha_rad": 0.1}})"); },
         "not an r2dlidard-state file"},
        {"a JSON array", [] { return std::string("[1, 2, 3]"); }, "not a JSON object"},
        {"quality nested 100000 levels deep (a stack overflow when copied)",
         [] {
             json j = sample_json();
             j["calibration"]["quality"] = "MARK";
             const std::string s = j.dump();
             const std::string marker = "\"quality\":\"MARK\"";
             const auto at = s.find(marker);
             return s.substr(0, at) + "\"quality\":{\"a\":" + std::string(100000, '[') + std::string(100000, ']') + "}" +
                    s.substr(at + marker.size());
         },
         "nested deeper than 64 levels"},
    };

    for (const Case& c : cases) {
        DYNAMIC_SECTION(c.name) {
            TempDir dir;
            const StateStore store(options_in(dir));
            const std::string bytes = c.bytes();
            write_plain_file(store.path(), bytes);

            r2d::log::Capture capture;
            StateStore::Loaded loaded;
            REQUIRE_NOTHROW(loaded = store.load(kNow));
            INFO(loaded.message);
            CHECK(loaded.source == StateStore::Source::corrupt);
            CHECK(loaded.state.installation.alpha_rad == 1.5 * kDeg);  // the defaults
            CHECK_FALSE(loaded.state.calibrated());
            CHECK_THAT(loaded.message, Catch::Contains(c.problem));
            CHECK_THAT(loaded.message, Catch::Contains(store.path().string()));
            CHECK(capture.count(c.problem, r2d::log::Level::warn) == 1);
            // Nothing lost: the bad file sits beside, byte for byte, out of the next save's way.
            const std::string aside = store.path().string() + ".corrupt-1797424496";
            REQUIRE(loaded.moved_aside);
            CHECK(loaded.moved_aside->string() == aside);
            CHECK(read_file(aside) == bytes);
            CHECK_FALSE(std::filesystem::exists(store.path()));
            REQUIRE_FALSE(store.save(loaded.state, kNow));
            CHECK(store.load(kNow).source == StateStore::Source::file);
        }
    }
}

TEST_CASE("StateStore: a quality summary nested within the bound loads", "[state]") {
    TempDir dir;
    const StateStore store(options_in(dir));
    json j = sample_json();
    json deep = json::object({{"leaf", 1}});
    for (int i = 0; i < 40; ++i) deep = json::object({{"level", deep}});
    j["calibration"]["quality"] = deep;
    write_plain_file(store.path(), j.dump());
    const StateStore::Loaded loaded = store.load(kNow);
    INFO(loaded.message);
    CHECK(loaded.source == StateStore::Source::file);
    CHECK(loaded.state.quality == deep);
}

TEST_CASE("StateStore: a history written before sweep ids were kept loads with id 0", "[state]") {
    json j = sample_json();
    for (json& entry : j["alpha_history"]) entry.erase("sweep");
    TempDir dir;
    const StateStore store(options_in(dir));
    write_plain_file(store.path(), j.dump(2));
    const StateStore::Loaded loaded = store.load(kNow);
    INFO(loaded.message);
    REQUIRE(loaded.source == StateStore::Source::file);
    REQUIRE(loaded.state.alpha_history.size() == sample_state().alpha_history.size());
    for (const AlphaRecord& a : loaded.state.alpha_history) CHECK(a.sweep_id == 0);
}

TEST_CASE("state_from_text reads in memory what load reads from the file", "[state]") {
    struct Case {
        const char* name;
        std::string text;
        const char* problem;  ///< expected in the error; nullptr: read
    };
    const std::string deep = std::string(100, '[') + std::string(100, ']');
    const std::vector<Case> cases = {
        {"the saved file", sample_json().dump(2), nullptr},
        {"empty", "", "it is empty"},
        {"white space", " \n\t", "only white space"},
        {"too deep", deep, "nested deeper than 64 levels"},
        {"not JSON", "{\"format\":", "not valid JSON"},
        {"wrong format", R"({"format": "other"})", "format"},
    };
    for (const Case& c : cases) {
        SECTION(c.name) {
            const auto parsed = state_from_text(c.text, 1000);
            TempDir dir;
            const StateStore store(options_in(dir));
            write_plain_file(store.path(), c.text);
            const StateStore::Loaded loaded = store.load(kNow);
            if (c.problem == nullptr) {
                REQUIRE(parsed);
                CHECK(loaded.source == StateStore::Source::file);
                CHECK(parsed->pipeline == loaded.state.pipeline);
            } else {
                REQUIRE_FALSE(parsed);
                CHECK_THAT(parsed.error().message, Catch::Contains(c.problem));
                CHECK(loaded.source == StateStore::Source::corrupt);
                CHECK_THAT(loaded.message, Catch::Contains(parsed.error().message));
            }
        }
    }
}

TEST_CASE("StateStore: a directory in the file's place is moved aside too", "[state]") {
    TempDir dir;
    const StateStore store(options_in(dir));
    std::filesystem::create_directory(store.path());
    write_plain_file(store.path() / "something", "inside");
    const auto loaded = store.load(kNow);
    CHECK(loaded.source == StateStore::Source::corrupt);
    CHECK_THAT(loaded.message, Catch::Contains("it is a directory"));
    REQUIRE(loaded.moved_aside);
    CHECK(read_file(*loaded.moved_aside / "something") == "inside");
    REQUIRE_FALSE(store.save(loaded.state, kNow));
}

TEST_CASE("StateStore: two corrupt files in the same second both survive", "[state]") {
    TempDir dir;
    const StateStore store(options_in(dir));
    write_plain_file(store.path(), "first");
    const auto a = store.load(kNow);
    write_plain_file(store.path(), "second");
    const auto b = store.load(kNow);
    REQUIRE(a.moved_aside);
    REQUIRE(b.moved_aside);
    CHECK(*a.moved_aside != *b.moved_aside);
    CHECK(read_file(*a.moved_aside) == "first");
    CHECK(read_file(*b.moved_aside) == "second");
}

TEST_CASE("StateStore: an unreadable file gives the defaults and a warning, and is moved aside", "[state]") {
    TempDir dir;
    ::chmod(dir.path().c_str(), 0777);
    const StateStore store(options_in(dir));
    REQUIRE_FALSE(store.save(sample_state(), kNow));
    ::chmod(store.path().c_str(), 0000);
    // Root reads anything: the load runs as "nobody" then.
    const auto out = r2d::test::run_unprivileged([&]() -> std::string {
        const auto loaded = store.load(kNow);
        return std::string(r2d::daemon::to_string(loaded.source)) + "|" + loaded.message + "|" +
               (loaded.state.installation.alpha_rad == 1.5 * kDeg ? "defaults" : "not defaults");
    });
    if (!out) {
        WARN("cannot drop privileges here: the permission check is skipped");
        return;
    }
    INFO(*out);
    CHECK(out->rfind("unreadable|", 0) == 0);
    CHECK_THAT(*out, Catch::Contains("Permission denied"));
    CHECK_THAT(*out, Catch::EndsWith("|defaults"));
    // Not left where the next save would destroy it.
    CHECK_THAT(*out, Catch::Contains("kept as " + store.path().string() + ".unreadable-1797424496"));
    CHECK(list_dir(dir.path()) == std::set<std::string>{"state.json.unreadable-1797424496"});
}

TEST_CASE("StateStore: save into a read-only directory is a clear error", "[state]") {
    TempDir dir;
    ::chmod(dir.path().c_str(), 0755);
    const auto ro = dir / "state";
    std::filesystem::create_directory(ro);
    ::chmod(ro.c_str(), 0555);
    StateStore::Options o = options_in(dir);
    o.directory = ro;
    const StateStore store(o);
    const auto out = r2d::test::run_unprivileged([&]() -> std::string {
        const auto err = store.save(sample_state(), kNow);
        return err ? err->message : "saved";
    });
    if (!out) {
        WARN("cannot drop privileges here: the permission check is skipped");
        return;
    }
    CHECK_THAT(*out, Catch::Contains((ro / "state.json").string()));
    CHECK_THAT(*out, Catch::Contains("Permission denied"));
    CHECK(list_dir(ro).empty());
}

TEST_CASE("StateStore: values that cannot be stored faithfully are refused, the old file kept", "[state]") {
    TempDir dir;
    const StateStore store(options_in(dir));
    REQUIRE_FALSE(store.save(sample_state(), kNow));
    const std::string before = read_file(store.path());

    CalibrationState s = sample_state();
    SECTION("a NaN in the installation") {
        s.installation.t_m.y() = std::numeric_limits<double>::quiet_NaN();
        const auto err = store.save(s, kNow);
        REQUIRE(err);
        CHECK_THAT(err->message, Catch::Contains("non-finite"));
    }
    SECTION("an infinite covariance entry") {
        s.covariance(1, 1) = std::numeric_limits<double>::infinity();
        const auto err = store.save(s, kNow);
        REQUIRE(err);
        CHECK_THAT(err->message, Catch::Contains("covariance holds a non-finite value"));
    }
    SECTION("a covariance that does not match its names") {
        s.covariance_params.pop_back();
        const auto err = store.save(s, kNow);
        REQUIRE(err);
        CHECK_THAT(err->message, Catch::Contains("3x3 but names 2 parameters"));
    }
    SECTION("an accepted alpha without a value") {
        s.alpha_history.back().accepted = true;
        const auto err = store.save(s, kNow);
        REQUIRE(err);
        CHECK_THAT(err->message, Catch::Contains("accepted alpha estimate"));
    }
    CHECK(read_file(store.path()) == before);
}

TEST_CASE("StateStore: invalid UTF-8 in a reason is stored, not thrown on", "[state]") {
    TempDir dir;
    const StateStore store(options_in(dir));
    CalibrationState s;
    store.append_alpha(s, AlphaRecord{1, 0.0, 0.0, false, std::string("bad \xff\xfe bytes")});
    REQUIRE_FALSE(store.save(s, kNow));
    const auto loaded = store.load(kNow);
    REQUIRE(loaded.source == StateStore::Source::file);
    CHECK_THAT(loaded.state.alpha_history.back().reason, Catch::StartsWith("bad "));
}

TEST_CASE("StateStore: load removes the temporaries of an interrupted save", "[state]") {
    TempDir dir;
    const StateStore store(options_in(dir));
    REQUIRE_FALSE(store.save(sample_state(), kNow));
    write_plain_file(dir / (r2d::daemon::temporary_prefix(store.path()) + "AbC123"), "half a fil");
    write_plain_file(dir / "unrelated.txt", "keep");
    const auto loaded = store.load(kNow);
    CHECK(loaded.source == StateStore::Source::file);
    CHECK(list_dir(dir.path()) == std::set<std::string>{"state.json", "unrelated.txt"});
}
