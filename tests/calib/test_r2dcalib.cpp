// The r2dcalib program end to end: a sweep synthesised in process and written with write_sweep,
// then the real binary run on it; the JSON it writes (ok, α recovered within its own sigma, the
// truth beside the estimate) and its exit codes for a missing, a corrupt and an uncalibratable
// file, and for bad usage.
#include "calib_scenes.hpp"

#include "r2d/calib/sweep_file.hpp"

#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>

#include <fcntl.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <limits>
#include <sstream>

#ifndef R2DCALIB_PATH
#error "R2DCALIB_PATH must name the r2dcalib binary"
#endif

extern char** environ;

using namespace r2d::calib;
using r2d::calib::test::deg;
namespace fs = std::filesystem;

namespace {

struct Run {
    int exit_code = -1;
    std::string output;  // stdout and stderr
};

// Runs r2dcalib with `args`, its output into a file (no pipe to drain), and waits for it.
Run run_r2dcalib(const std::vector<std::string>& args, const fs::path& dir) {
    const fs::path log = dir / "r2dcalib.log";
    posix_spawn_file_actions_t actions;
    posix_spawn_file_actions_init(&actions);
    posix_spawn_file_actions_addopen(&actions, 1, log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    posix_spawn_file_actions_adddup2(&actions, 1, 2);
    std::vector<std::string> argv_strings{R2DCALIB_PATH};
    argv_strings.insert(argv_strings.end(), args.begin(), args.end());
    std::vector<char*> argv;
    for (auto& s : argv_strings) argv.push_back(s.data());
    argv.push_back(nullptr);
    pid_t pid = -1;
    const int rc = posix_spawn(&pid, R2DCALIB_PATH, &actions, nullptr, argv.data(), environ);
    posix_spawn_file_actions_destroy(&actions);
    Run run;
    if (rc != 0) return run;
    int status = 0;
    while (waitpid(pid, &status, 0) < 0 && errno == EINTR) {
    }
    run.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
    std::ifstream in(log);
    std::stringstream text;
    text << in.rdbuf();
    run.output = text.str();
    return run;
}

nlohmann::json read_json(const fs::path& p) {
    std::ifstream in(p);
    return nlohmann::json::parse(in, nullptr, false);
}

struct TempDir {
    fs::path path;
    TempDir() {
        std::string templ = (fs::temp_directory_path() / "r2dcalib-test-XXXXXX").string();
        path = mkdtemp(templ.data()) ? fs::path(templ) : fs::path();
    }
    ~TempDir() {
        std::error_code ec;
        if (!path.empty()) fs::remove_all(path, ec);
    }
};

RigInstallation truth() {
    RigInstallation rig;
    rig.alpha_rad = deg(2.0);
    rig.gamma_rad = deg(0.4);
    rig.t_m = {-0.015, 0.02, 0.0};
    return rig;
}

void write_file(const fs::path& p, const Sweep& sweep, const SweepFileMeta& meta) {
    std::ofstream out(p, std::ios::binary);
    write_sweep(out, sweep, meta);
}

}  // namespace

TEST_CASE("r2dcalib calibrates a synthetic sweep file and writes its result as JSON") {
    TempDir dir;
    REQUIRE(!dir.path.empty());
    SweepFileMeta meta;
    meta.source = "test_r2dcalib";
    meta.truth = truth();
    const fs::path sweep_path = dir.path / "room.r2dsweep";
    write_file(sweep_path, test::sweep_of(test::analysis_room(), truth(), 10.0, 21), meta);

    for (const char* pipeline : {"paper", "joint"}) {
        const fs::path json_path = dir.path / (std::string(pipeline) + ".json");
        const Run run = run_r2dcalib({sweep_path.string(), "--pipeline", pipeline, "--json", json_path.string()}, dir.path);
        INFO(pipeline << ":\n" << run.output);
        REQUIRE(run.exit_code == 0);
        const nlohmann::json j = read_json(json_path);
        REQUIRE(j.is_object());
        CHECK(j["format"] == "r2dcalib-result");
        CHECK(j["version"] == 1);
        CHECK(j["pipeline"] == pipeline);
        CHECK(j["ok"] == true);
        CHECK(j["input"]["scans"] == 720);
        CHECK(j["input"]["source"] == "test_r2dcalib");
        // α in display units (deg), its sigma, and the truth from the file beside it.
        const auto& alpha = j["params"]["alpha"];
        CHECK(alpha["unit"] == "deg");
        CHECK(alpha["truth"].get<double>() == Approx(2.0).margin(1e-12));
        const double sigma = alpha["sigma"].get<double>();
        REQUIRE(sigma > 0.0);
        CHECK(std::abs(alpha["value"].get<double>() - 2.0) < 5.0 * sigma);
        CHECK(alpha["error"].get<double>() == Approx(alpha["value"].get<double>() - 2.0).margin(1e-12));
        CHECK(j["installation"]["alpha_rad"].get<double>() == Approx(alpha["value_si"].get<double>()).margin(0.0));
        CHECK(j["truth"]["alpha_rad"].get<double>() == Approx(deg(2.0)).margin(1e-15));
        CHECK(j["metrics"]["has_ceiling"] == true);
        CHECK(j["metrics"]["ceiling"]["stats"]["within_15mm_pct"].get<double>() > 50.0);
        // The printed report carries the same parameters and the truth column.
        CHECK(run.output.find("alpha") != std::string::npos);
        CHECK(run.output.find("truth") != std::string::npos);
        CHECK(run.output.find("ceiling*") != std::string::npos);

        if (std::string_view(pipeline) == "paper") {
            CHECK(j["diagnostics"].contains("alpha_front_deg"));
            CHECK(j["diagnostics"].contains("alpha_front_minus_followed_deg"));
            CHECK(j["diagnostics"].contains("drho_front_mm"));
            // δρ from the bias stage: estimated, with a sigma, in mm, the truth (0) within 5σ.
            const auto& drho = j["params"]["drho"];
            CHECK(drho["unit"] == "mm");
            CHECK(drho["estimated"] == true);
            const double drho_sigma = drho["sigma"].get<double>();
            REQUIRE(drho_sigma > 0.0);
            CHECK(std::abs(drho["value"].get<double>()) < 5.0 * drho_sigma);
            CHECK(j["installation"]["range_offset_m"].get<double>() == Approx(drho["value_si"].get<double>()).margin(0.0));
            // A result is a valid --initial: the uncalibrated pipeline then reports it back.
            const fs::path again = dir.path / "again.json";
            const Run re = run_r2dcalib({sweep_path.string(), "--pipeline", "uncalibrated", "--initial",
                                         json_path.string(), "--json", again.string()},
                                        dir.path);
            INFO(re.output);
            REQUIRE(re.exit_code == 0);
            CHECK(read_json(again)["installation"] == j["installation"]);
        }
    }
}

TEST_CASE("r2dcalib exit codes: missing file, corrupt file, failed calibration, usage") {
    TempDir dir;
    REQUIRE(!dir.path.empty());
    const fs::path json_path = dir.path / "out.json";

    SECTION("a missing file: 3, and the message names it") {
        const Run run = run_r2dcalib({(dir.path / "nothing.r2dsweep").string()}, dir.path);
        CHECK(run.exit_code == 3);
        CHECK(run.output.find("cannot open") != std::string::npos);
        CHECK(run.output.find("nothing.r2dsweep") != std::string::npos);
    }
    SECTION("a corrupt file: 4, with the reader's reason") {
        const Sweep sweep = test::sweep_of(test::analysis_room(), truth(), 10.0, 22, 1.0, 10.0);
        std::ostringstream bytes;
        write_sweep(bytes, sweep);
        std::string text = bytes.str();
        text[text.size() / 2] = static_cast<char>(text[text.size() / 2] ^ 0x10);
        const fs::path bad = dir.path / "bad.r2dsweep";
        std::ofstream(bad, std::ios::binary) << text;
        const Run run = run_r2dcalib({bad.string(), "--json", json_path.string()}, dir.path);
        CHECK(run.exit_code == 4);
        CHECK(run.output.find("not a valid sweep file") != std::string::npos);
        CHECK(run.output.find("checksum mismatch") != std::string::npos);
        CHECK_FALSE(fs::exists(json_path));

        std::ofstream(dir.path / "text.r2dsweep") << "hello\n";
        CHECK(run_r2dcalib({(dir.path / "text.r2dsweep").string()}, dir.path).exit_code == 4);
    }
    SECTION("a sweep with no usable rays: the calibration fails, 1, and the JSON says why") {
        Sweep sweep = test::sweep_of(test::analysis_room(), truth(), 10.0, 23, 1.0, 10.0);
        sweep.range_m.setConstant(std::numeric_limits<double>::quiet_NaN());
        write_file(dir.path / "empty.r2dsweep", sweep, {});
        const Run run = run_r2dcalib({(dir.path / "empty.r2dsweep").string(), "--json", json_path.string()}, dir.path);
        INFO(run.output);
        CHECK(run.exit_code == 1);
        const nlohmann::json j = read_json(json_path);
        REQUIRE(j.is_object());
        CHECK(j["ok"] == false);
        CHECK(j["failure"].get<std::string>().find("too few valid rays") != std::string::npos);
        CHECK_FALSE(j.contains("metrics"));
    }
    SECTION("usage: no file, an unknown pipeline, an unusable --initial") {
        CHECK(run_r2dcalib({}, dir.path).exit_code == 2);
        CHECK(run_r2dcalib({"x.r2dsweep", "--pipeline", "zeng"}, dir.path).exit_code == 2);
        std::ofstream(dir.path / "initial.json") << R"({"installation": {"alpha_deg": 3}})";
        const Run run = run_r2dcalib({"x.r2dsweep", "--initial", (dir.path / "initial.json").string()}, dir.path);
        CHECK(run.exit_code == 5);
        CHECK(run.output.find("unknown key \"alpha_deg\"") != std::string::npos);
        // Nested beyond any installation: refused before it is parsed, as is a missing file.
        std::ofstream(dir.path / "deep.json") << std::string(100000, '[') << std::string(100000, ']');
        const Run deep = run_r2dcalib({"x.r2dsweep", "--initial", (dir.path / "deep.json").string()}, dir.path);
        CHECK(deep.exit_code == 5);
        CHECK(deep.output.find("nested deeper than 32 levels") != std::string::npos);
        const Run missing = run_r2dcalib({"x.r2dsweep", "--initial", (dir.path / "none.json").string()}, dir.path);
        CHECK(missing.exit_code == 5);
        CHECK(missing.output.find("cannot open: No such file or directory") != std::string::npos);
    }
}
