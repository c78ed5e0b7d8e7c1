// r2dcalib: offline calibration of a recorded sweep (docs/r2dcalib.md). Reads a sweep file
// (docs/sweep-file.md), runs a pipeline (uncalibrated | paper | joint), prints the parameters
// with their standard deviations in display units (and the truth beside them when the file
// carries it) and the quality metrics, and writes the result as JSON.
//
// Exit codes: 0 calibrated, 1 the calibration failed (the JSON still says why), 2 usage,
// 3 the sweep file cannot be opened, 4 it is not a valid sweep file, 5 --initial is unusable,
// 6 the JSON cannot be written.
#include "r2d/calib/json.hpp"
#include "r2d/calib/params.hpp"
#include "r2d/calib/pipeline.hpp"
#include "r2d/calib/sweep_file.hpp"
#include "r2d/common/json_text.hpp"

#include "r2d/common/cli.hpp"
#include <nlohmann/json.hpp>

#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <numbers>
#include <string>

using namespace r2d::calib;
using nlohmann::json;

namespace {

enum Exit : int {
    kOk = 0,
    kCalibrationFailed = 1,
    kUsage = 2,
    kCannotOpen = 3,
    kBadSweepFile = 4,
    kBadInitial = 5,
    kCannotWrite = 6,
};

// An installation file is a few hundred bytes, three levels deep: the bounds only refuse
// hostile or mistaken files before they cost memory or stack.
constexpr std::size_t kMaxInitialBytes = 1u << 20;
constexpr std::size_t kMaxInitialDepth = 32;

constexpr int kResultVersion = 1;

json result_json(const std::string& path, const Sweep& sweep, const SweepFileMeta& meta, const PipelineOutcome& out,
                 Eigen::Index valid_rays) {
    const CalibrationResult& r = out.result;
    const json params = params_json(r, meta.truth ? &*meta.truth : nullptr);
    const json covariance = covariance_json(r);
    json diagnostics = json::object();
    for (const auto& [key, value] : r.diagnostics) diagnostics[key] = value;
    json j = {{"format", "r2dcalib-result"},
              {"version", kResultVersion},
              {"input",
               {{"file", path},
                {"scans", sweep.scan_count()},
                {"steps", sweep.steps_per_scan()},
                {"rays", sweep.ray_count()},
                {"valid_rays", valid_rays},
                {"source", meta.source},
                {"device", meta.device},
                {"created_utc", meta.created_utc}}},
              {"pipeline", r.pipeline},
              {"ok", r.ok},
              {"seconds", r.seconds},
              {"iterations", r.iterations},
              {"params", params},
              {"installation", installation_json(r.installation)},
              {"covariance", covariance},
              {"diagnostics", diagnostics}};
    if (!r.ok) j["failure"] = r.failure;
    if (meta.truth) j["truth"] = installation_json(*meta.truth);
    if (r.ok) j["metrics"] = metrics_json(out.metrics);
    return j;
}

void print_result(std::FILE* human, const std::string& path, const Sweep& sweep, const SweepFileMeta& meta, const PipelineOutcome& out,
                  Eigen::Index valid_rays) {
    const CalibrationResult& r = out.result;
    std::fprintf(human, "%s: %lld scans x %lld steps, %lld rays (%lld valid)%s%s\n", path.c_str(),
                static_cast<long long>(sweep.scan_count()), static_cast<long long>(sweep.steps_per_scan()),
                static_cast<long long>(sweep.ray_count()), static_cast<long long>(valid_rays),
                meta.source.empty() ? "" : ", from ", meta.source.c_str());
    if (!r.ok) {
        std::fprintf(human, "pipeline %s FAILED after %.2f s: %s\n", r.pipeline.c_str(), r.seconds, r.failure.c_str());
    } else {
        std::fprintf(human, "pipeline %s: ok in %.2f s (%d iterations)\n", r.pipeline.c_str(), r.seconds, r.iterations);
    }
    std::fprintf(human, "\n  %-9s %14s %12s", "parameter", "estimate", "sigma");
    if (meta.truth) std::fprintf(human, " %12s %12s", "truth", "error");
    std::fprintf(human, "  unit\n");
    for (const ParamEstimate& e : r.params) {
        const double scale = display_scale(e.param);
        const char* unit = display_unit(e.param).data();
        std::fprintf(human, "  %-9s %14.5f", std::string(name(e.param)).c_str(), e.value * scale);
        if (!e.observable) std::fprintf(human, " %12s", "unobserv.");
        else if (!e.estimated) std::fprintf(human, " %12s", "held");
        else std::fprintf(human, " %12.5f", e.sigma * scale);
        if (meta.truth) {
            const double truth = get(*meta.truth, e.param);
            std::fprintf(human, " %12.5f %12.5f", truth * scale, (e.value - truth) * scale);
        }
        std::fprintf(human, "  %s\n", unit);
    }
    if (!r.diagnostics.empty()) {
        std::fprintf(human, "\n  diagnostics:");
        for (const auto& [key, value] : r.diagnostics) std::fprintf(human, " %s=%.6g", key.c_str(), value);
        std::fprintf(human, "\n");
    }
    if (!r.ok) return;
    const QualityMetrics& q = out.metrics;
    std::fprintf(human, "\n  quality (sweep corrected with this result, %zu planes):\n", q.planes.size());
    std::fprintf(human, "  %-8s %9s %10s %9s %9s %8s %11s %10s\n", "plane", "points", "mean|dev|", "rms", "in±15mm", "cells",
                "systematic", "thickness");
    const auto row = [human](const char* label, const DeviationStats& s) {
        std::fprintf(human, "  %-8s %9d %7.2f mm %6.2f mm %8.1f%% %8d %8.2f mm %7.2f mm\n", label, s.points, s.mean_abs_m * 1e3,
                    s.rms_m * 1e3, s.within_fraction * 100.0, s.cells, s.systematic_rms_m * 1e3, s.thickness_m * 1e3);
    };
    for (const PlaneMetrics& p : q.planes) {
        // The ceiling the metrics report (the largest) is marked.
        const bool reported = q.has_ceiling && p.plane.kind == PlaneKind::ceiling && p.stats.points == q.ceiling.stats.points &&
                              p.plane.offset_m == q.ceiling.plane.offset_m;
        row((std::string(to_string(p.plane.kind)) + (reported ? "*" : "")).c_str(), p.stats);
    }
    if (q.has_ceiling) std::fprintf(human, "  * the ceiling of the ceiling metrics\n");
    if (q.wall_thickness_m > 0.0) std::fprintf(human, "  mean wall thickness %.2f mm\n", q.wall_thickness_m * 1e3);
    if (!q.has_ceiling) std::fprintf(human, "  no ceiling found\n");
}

}  // namespace

int main(int argc, char** argv) {
    std::string sweep_path, pipeline_name = "paper", json_path, initial_path;
    r2d::cli::App app{"Calibrate the rig from a recorded sweep file (docs/r2dcalib.md)."};
    app.add_option("sweep", sweep_path, "the sweep file (docs/sweep-file.md)")->required();
    app.add_option("--pipeline", pipeline_name, "uncalibrated | paper | joint")
        ->check(r2d::cli::one_of({"uncalibrated", "paper", "joint"}))
        ->capture_default_str();
    app.add_option("--json", json_path, "write the result as JSON to this file ('-' for stdout)");
    app.add_option("--initial", initial_path,
                   "initial installation: a JSON file with an \"installation\" object (e.g. an earlier result)");
    if (const auto exit_code = app.parse(argc, argv)) return *exit_code == 0 ? kOk : kUsage;
    const Pipeline pipeline = *pipeline_from_name(pipeline_name);

    RigInstallation initial;
    if (!initial_path.empty()) {
        auto read = r2d::text::read_json_file(initial_path, kMaxInitialBytes, kMaxInitialDepth);
        if (!read) {
            std::fprintf(stderr, "r2dcalib: --initial %s: %s\n", initial_path.c_str(), read.error().message.c_str());
            return kBadInitial;
        }
        json& j = *read;
        if (!j.is_object() || !j.contains("installation")) {
            std::fprintf(stderr, "r2dcalib: --initial %s: not JSON with an \"installation\" object\n", initial_path.c_str());
            return kBadInitial;
        }
        auto read_initial = installation_from_json(j["installation"], initial);
        if (!read_initial) {
            std::fprintf(stderr, "r2dcalib: --initial %s: %s\n", initial_path.c_str(), read_initial.error().message.c_str());
            return kBadInitial;
        }
        initial = *read_initial;
    }

    std::ifstream file(sweep_path, std::ios::binary);
    if (!file) {
        std::fprintf(stderr, "r2dcalib: cannot open %s: %s\n", sweep_path.c_str(), std::strerror(errno));
        return kCannotOpen;
    }
    SweepReadResult read = read_sweep(file);
    if (!read.sweep) {
        std::fprintf(stderr, "r2dcalib: %s is not a valid sweep file: %s\n", sweep_path.c_str(), read.error.c_str());
        return kBadSweepFile;
    }
    const Sweep& sweep = *read.sweep;
    Eigen::Index valid = 0;
    for (Eigen::Index k = 0; k < sweep.ray_count(); ++k) valid += sweep.valid(k) ? 1 : 0;

    const PipelineOutcome out = run_pipeline(pipeline, sweep, initial);
    // With the JSON on stdout, the human report goes to stderr.
    print_result(json_path == "-" ? stderr : stdout, sweep_path, sweep, read.meta, out, valid);

    if (!json_path.empty()) {
        const std::string text = result_json(sweep_path, sweep, read.meta, out, valid).dump(2) + "\n";
        if (json_path == "-") {
            std::fwrite(text.data(), 1, text.size(), stdout);
        } else {
            std::ofstream o(json_path, std::ios::binary | std::ios::trunc);
            o << text;
            o.close();
            if (!o) {
                std::fprintf(stderr, "r2dcalib: cannot write %s: %s\n", json_path.c_str(), std::strerror(errno));
                return kCannotWrite;
            }
        }
    }
    if (!out.result.ok) {
        std::fprintf(stderr, "r2dcalib: calibration failed: %s\n", out.result.failure.c_str());
        return kCalibrationFailed;
    }
    return kOk;
}
