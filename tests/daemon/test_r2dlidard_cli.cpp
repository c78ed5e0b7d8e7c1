// r2dlidard's process shell without devices: --version, --check-config on a valid and on broken
// configurations (exit 78, EX_CONFIG, with FILE:LINE:COLUMN and the key), a bad command line, and
// a control socket it cannot bind (exit 1, the path named).
#include "daemon_test_util.hpp"
#include "support/child_process.hpp"

#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>

using r2d::test::TempDir;
using r2d::test_support::ExitStatus;
using r2d::test_support::run_program;

TEST_CASE("r2dlidard --check-config, --version and startup errors", "[daemon][cli]") {
    TempDir dir;
    const auto version = run_program(R2DLIDARD_PATH, {"--version"});
    CHECK(version.status == ExitStatus::exited(0));
    CHECK(version.stdout_text.rfind("r2dlidard ", 0) == 0);

    // The shipped files are valid and print the effective configuration as JSON.
    for (const char* file : {R2D_SOURCE_DIR "/config/r2dlidard.toml", R2D_SOURCE_DIR "/config/sim/r2dlidard-sim.toml"}) {
        const auto ok = run_program(R2DLIDARD_PATH, {"--config", file, "--check-config"});
        INFO(file << ": " << ok.stderr_text);
        CHECK(ok.status == ExitStatus::exited(0));
        const auto j = nlohmann::json::parse(ok.stdout_text, nullptr, false);
        REQUIRE(j.is_object());
        CHECK(j.contains("lidar"));
        CHECK(j.contains("online_bias"));
    }

    const auto bad_config = [&](const std::string& text) {
        const auto path = (dir / "bad.toml").string();
        r2d::test::write_plain_file(path, text);
        return run_program(R2DLIDARD_PATH, {"--config", path, "--check-config"});
    };
    auto r = bad_config("[scan]\nspeed_deg_s = \"fast\"\n");
    CHECK(r.status == ExitStatus::exited(78));
    CHECK_THAT(r.stderr_text, Catch::Contains("bad.toml:2:15") && Catch::Contains("scan.speed_deg_s"));
    r = bad_config("[lidar]\ndevise = \"/dev/ttyACM0\"\n");
    CHECK(r.status == ExitStatus::exited(78));
    CHECK_THAT(r.stderr_text, Catch::Contains("bad.toml:2:1") && Catch::Contains("lidar.devise"));
    r = bad_config("[lidar\n");
    CHECK(r.status == ExitStatus::exited(78));
    CHECK_THAT(r.stderr_text, Catch::Contains("bad.toml:1:"));
    r = run_program(R2DLIDARD_PATH, {"--config", (dir / "missing.toml").string(), "--check-config"});
    CHECK(r.status == ExitStatus::exited(78));
    CHECK_THAT(r.stderr_text, Catch::Contains("missing.toml"));

    CHECK(run_program(R2DLIDARD_PATH, {"--no-such-option"}).status == ExitStatus::exited(2));
    CHECK(run_program(R2DLIDARD_PATH, {"--log-level", "loud", "--check-config"}).status == ExitStatus::exited(2));

    // A socket path in a directory that does not exist: the daemon cannot start, and says where.
    const auto path = (dir / "r2dlidard.toml").string();
    r2d::test::write_plain_file(path, "[control]\nsocket = \"" + (dir / "no" / "such" / "r2d.sock").string() +
                                          "\"\n[state]\ndirectory = \"" + (dir / "state").string() + "\"\n");
    r = run_program(R2DLIDARD_PATH, {"--config", path});
    CHECK(r.status == ExitStatus::exited(1));
    CHECK_THAT(r.stderr_text, Catch::Contains("control socket") && Catch::Contains("no/such/r2d.sock"));
}
