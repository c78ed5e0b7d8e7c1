// The online α loop over thousands of sweeps, in process: the simulator's sweep generator (the
// §3.1 room, the realistic installation) with the truth changing as a robot's mount does — random
// knocks of 0.005° to 2° (log-uniform, either sign) at random sweeps, a third of them in the middle
// of a sweep, and a slow drift — through the bias stage and the online controller that r2dlidard
// runs (calib::find_bias_angle with its change test, daemon::OnlineBias with its filter).
//
// It prints, per range noise: the single-sweep σ (the stage's own and the spread against the truth),
// the steady-state RMS of the α in use (and of the filter's) against the truth over sweeps with no
// knock in the 10 before, and its ratio to the single-sweep σ; change detections, and those with no
// knock in the 20 sweeps before them (false); the delay, in complete sweeps after a knock of at
// least 5 single-sweep σ, until the α in use is within 3σ of the truth (median, p95, max); what
// became of each mixed sweep (rejected as mixed, rejected otherwise, held, fused); the longest run
// of sweeps with |α − truth| > 3σ outside a knock's own transient (its sweep and the two complete
// sweeps after it); and the CPU time of the bias stage plus the controller per sweep.
//
//   online_bias_longrun [--sweeps 2000] [--sigma 10 --sigma 30] [--knocks 20] [--seed 1]
//                       [--drift-deg-per-hour 0.01] [--json FILE]
// Each noise level runs on its own thread.
#include "r2d/calib/bias.hpp"
#include "r2d/common/cli.hpp"
#include "r2d/common/units.hpp"
#include "r2d/daemon/online_bias.hpp"
#include "r2d/sim/reference_scenes.hpp"
#include "r2d/sim/rig.hpp"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <fstream>
#include <random>
#include <string>
#include <thread>
#include <vector>

namespace {

using namespace r2d;
using units::deg_to_rad;
using units::rad_to_deg;

constexpr double kScanPeriodS = 0.025;
constexpr double kPanSpeedDegS = 20.0;
constexpr double kSweepS = 360.0 / kPanSpeedDegS;

struct Knock {
    int sweep = 0;
    double fraction = 0.0;  ///< of the sweep's time; 0: between sweeps (before this one)
    double size_rad = 0.0;
};

struct RunOptions {
    double sigma_mm = 10.0;
    int sweeps = 2000;
    int knocks = 20;
    std::uint64_t seed = 1;
    double drift_deg_per_hour = 0.01;
};

/// One sweep's outcome.
struct SweepRecord {
    double truth_start_rad = 0.0;     ///< α at the sweep's start
    double truth_end_rad = 0.0;       ///< α at the sweep's end
    bool mixed = false;               ///< a knock inside it
    double knock_rad = 0.0;           ///< the knock at its start or inside it
    double knock_fraction = 0.0;
    daemon::BiasVerdict verdict = daemon::BiasVerdict::rejected;
    std::string reason;
    std::optional<daemon::BiasFilterStep> step;
    double measured_rad = 0.0;
    double measured_sigma_rad = 0.0;
    double applied_rad = 0.0;         ///< the α in use after the decision
    double filter_rad = 0.0;
    bool change_detected = false;     ///< the filter restarted on this sweep
    double cpu_ms = 0.0;
};

double thread_cpu_ms() {
    timespec ts{};
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
    return static_cast<double>(ts.tv_sec) * 1e3 + static_cast<double>(ts.tv_nsec) * 1e-6;
}

double percentile(std::vector<double> v, double p) {
    if (v.empty()) return std::nan("");
    std::sort(v.begin(), v.end());
    const auto i = static_cast<std::size_t>(std::ceil(p * static_cast<double>(v.size()))) - 1;
    return v[std::min(i, v.size() - 1)];
}

/// Knock sweeps spread at random (at most one per sweep, none in the first 30), a third mid-sweep.
std::vector<Knock> draw_knocks(const RunOptions& o, std::mt19937_64& rng) {
    std::vector<Knock> knocks;
    std::uniform_int_distribution<int> sweep_of(30, std::max(31, o.sweeps - 1));
    std::uniform_real_distribution<double> log_size(std::log(0.005), std::log(2.0));
    std::uniform_real_distribution<double> fraction_of(0.1, 0.9);
    std::bernoulli_distribution negative(0.5);
    for (int k = 0; k < o.knocks; ++k) {
        Knock knock;
        do knock.sweep = sweep_of(rng);
        while (std::any_of(knocks.begin(), knocks.end(), [&](const Knock& other) { return other.sweep == knock.sweep; }));
        knock.fraction = k % 3 == 0 ? fraction_of(rng) : 0.0;
        knock.size_rad = deg_to_rad(std::exp(log_size(rng))) * (negative(rng) ? -1.0 : 1.0);
        knocks.push_back(knock);
    }
    std::sort(knocks.begin(), knocks.end(), [](const Knock& a, const Knock& b) { return a.sweep < b.sweep; });
    return knocks;
}

/// The simulated truth: α₀ + drift·t + the knocks up to t.
struct Truth {
    double alpha0_rad;
    double drift_rad_per_s;
    const std::vector<Knock>* knocks;
    [[nodiscard]] double at(double t_s) const {
        double a = alpha0_rad + drift_rad_per_s * t_s;
        for (const Knock& k : *knocks)
            if ((k.sweep + k.fraction) * kSweepS <= t_s) a += k.size_rad;
        return a;
    }
};

calib::Sweep sweep_for(int i, const Truth& truth, const RunOptions& o, const Knock* mid_knock, const sim::Scene& room) {
    sim::SweepSpec spec;
    spec.rig.installation = sim::reference::realistic_installation();
    const double start_s = i * kSweepS;
    // The drift within one sweep is a few hundredths of its σ: the sweep's middle stands for it.
    spec.rig.installation.alpha_rad = truth.at(start_s) + truth.drift_rad_per_s * kSweepS / 2.0;
    spec.rig.placement.pan_origin_m = {0.0, 0.0, 1.0};
    spec.range.sigma_mm = o.sigma_mm;
    spec.pan_speed_rad_per_s = deg_to_rad(kPanSpeedDegS);
    spec.scan_period_s = kScanPeriodS;
    spec.start_time_s = start_s;
    spec.seed = o.seed * 1000003ULL + static_cast<std::uint64_t>(i);
    if (mid_knock) {
        calib::RigInstallation knocked = spec.rig.installation;
        knocked.alpha_rad += mid_knock->size_rad;
        spec.installation_changes.push_back(
            {static_cast<std::int64_t>((start_s + mid_knock->fraction * kSweepS) * 1e9), knocked});
    }
    return sim::synthesize_sweep(room, spec);
}

std::vector<SweepRecord> run(const RunOptions& o, const std::vector<Knock>& knocks) {
    const sim::Scene room = sim::reference::analysis_room();
    const double alpha0 = sim::reference::realistic_installation().alpha_rad;
    const Truth truth{alpha0, deg_to_rad(o.drift_deg_per_hour) / 3600.0, &knocks};
    // A full calibration to start from: within its σ of the truth.
    std::mt19937_64 rng(o.seed ^ 0x63616c6962ULL);
    const double calibration_sigma = deg_to_rad(0.001);
    daemon::OnlineBias online({}, alpha0 + calibration_sigma * std::normal_distribution<double>()(rng), calibration_sigma);
    calib::BiasOptions stage;
    stage.range_offset_m = sim::reference::realistic_installation().range_offset_m;  // calibrated
    stage.fit_range_offset = false;
    std::vector<SweepRecord> records;
    for (int i = 0; i < o.sweeps; ++i) {
        const auto knock = std::find_if(knocks.begin(), knocks.end(), [&](const Knock& k) { return k.sweep == i; });
        const Knock* mid = knock != knocks.end() && knock->fraction > 0.0 ? &*knock : nullptr;
        const calib::Sweep sweep = sweep_for(i, truth, o, mid, room);
        SweepRecord r;
        r.mixed = mid != nullptr;
        if (knock != knocks.end()) {
            r.knock_rad = knock->size_rad;
            r.knock_fraction = knock->fraction;
        }
        r.truth_start_rad = truth.at(i * kSweepS);
        r.truth_end_rad = truth.at((i + 1) * kSweepS - 1e-6);  // its last instant: a knock at the next start is not in it
        const double c0 = thread_cpu_ms();
        const calib::BiasResult result = calib::find_bias_angle(sweep, stage);
        const daemon::BiasDecision d =
            online.update(result, 0.0, static_cast<std::int64_t>((i + 1) * kSweepS * 1e9), static_cast<std::uint64_t>(i + 1));
        r.cpu_ms = thread_cpu_ms() - c0;
        r.verdict = d.verdict;
        r.reason = d.reason;
        if (d.filter_step) r.step = d.filter_step->step;
        r.measured_rad = d.alpha_measured_rad;
        r.measured_sigma_rad = d.alpha_measured_sigma_rad;
        r.applied_rad = online.alpha_rad();
        r.filter_rad = d.filter.alpha_rad;
        r.change_detected = r.step == daemon::BiasFilterStep::changed;
        if (std::getenv("R2D_LONGRUN_TRACE"))
            std::fprintf(stderr, "%5.0f mm sweep %4d truth %.5f measured %.5f ± %.5f applied %.5f filter %.5f %s %s\n",
                         o.sigma_mm, i, rad_to_deg(r.truth_end_rad), rad_to_deg(r.measured_rad),
                         rad_to_deg(r.measured_sigma_rad), rad_to_deg(r.applied_rad), rad_to_deg(r.filter_rad),
                         std::string(daemon::to_string(r.verdict)).c_str(), r.reason.c_str());
        records.push_back(std::move(r));
    }
    return records;
}

struct Figures {
    double sigma_mm = 0.0;
    int sweeps = 0;
    double single_sigma_deg = 0.0;       ///< median of the stage's σ on whole sweeps
    double single_spread_deg = 0.0;      ///< RMS(measured − truth) on whole fused sweeps
    double steady_rms_deg = 0.0, steady_ratio = 0.0;
    double steady_filter_rms_deg = 0.0;
    int steady_sweeps = 0;
    int changes = 0, false_changes = 0;
    int big_knocks = 0;
    double delay_median = 0.0, delay_p95 = 0.0, delay_max = 0.0;
    int mixed = 0, mixed_rejected_as_mixed = 0, mixed_rejected_other = 0, mixed_held = 0, mixed_fused = 0;
    double mixed_fused_max_error_sigma = 0.0;  ///< from the nearer of the α before and after
    int mixed_part_way = 0;                     ///< fused and more than 3σ from both
    std::vector<std::string> mixed_lines;  ///< each mixed sweep: knock, where, what became of it
    int longest_off_run = 0;
    int whole_rejected = 0;
    double cpu_median_ms = 0.0, cpu_p95_ms = 0.0, cpu_max_ms = 0.0;
};

bool fused(const SweepRecord& r) {
    return r.step && (*r.step == daemon::BiasFilterStep::fused || *r.step == daemon::BiasFilterStep::initialised);
}

/// Delays (complete sweeps after the knock until |α − truth| ≤ 3σ) of knocks of ≥ 5σ.
std::vector<double> knock_delays(const std::vector<SweepRecord>& recs, const std::vector<Knock>& knocks, double sigma) {
    std::vector<double> delays;
    for (const Knock& k : knocks) {
        if (std::abs(k.size_rad) < 5.0 * sigma) continue;
        const int first_whole = k.fraction > 0.0 ? k.sweep + 1 : k.sweep;
        int delay = 0;
        for (int i = first_whole; i < static_cast<int>(recs.size()); ++i) {
            ++delay;
            if (std::abs(recs[static_cast<std::size_t>(i)].applied_rad - recs[static_cast<std::size_t>(i)].truth_end_rad) <=
                3.0 * sigma)
                break;
        }
        delays.push_back(delay);
    }
    return delays;
}

/// Sweeps inside a knock's transient: its own and the two complete sweeps after it.
std::vector<bool> transient_mask(std::size_t n, const std::vector<Knock>& knocks) {
    std::vector<bool> mask(n, false);
    for (const Knock& k : knocks) {
        const int last = k.sweep + (k.fraction > 0.0 ? 3 : 2);
        for (int i = k.sweep; i <= last && i < static_cast<int>(n); ++i) mask[static_cast<std::size_t>(i)] = true;
    }
    return mask;
}

void single_sweep_figures(const std::vector<SweepRecord>& recs, Figures& f) {
    std::vector<double> sigmas;
    double sum_sq = 0.0;
    int n = 0;
    for (const SweepRecord& r : recs) {
        if (r.mixed || r.measured_sigma_rad <= 0.0) continue;
        sigmas.push_back(r.measured_sigma_rad);
        if (fused(r)) {
            // The measurement stands for the sweep's middle; the drift over half a sweep is negligible.
            sum_sq += std::pow(r.measured_rad - r.truth_end_rad, 2);
            ++n;
        }
        f.whole_rejected += r.verdict == daemon::BiasVerdict::rejected ? 1 : 0;
    }
    f.single_sigma_deg = rad_to_deg(percentile(sigmas, 0.5));
    f.single_spread_deg = n > 0 ? rad_to_deg(std::sqrt(sum_sq / n)) : std::nan("");
}

void steady_state_figures(const std::vector<SweepRecord>& recs, const std::vector<Knock>& knocks, Figures& f) {
    double sum_sq = 0.0, filter_sum_sq = 0.0;
    int last_knock = -1000;
    std::size_t next = 0;
    for (std::size_t i = 0; i < recs.size(); ++i) {
        while (next < knocks.size() && knocks[next].sweep <= static_cast<int>(i)) last_knock = knocks[next++].sweep;
        if (static_cast<int>(i) - last_knock < 10 || i < 10) continue;
        sum_sq += std::pow(recs[i].applied_rad - recs[i].truth_end_rad, 2);
        filter_sum_sq += std::pow(recs[i].filter_rad - recs[i].truth_end_rad, 2);
        ++f.steady_sweeps;
    }
    f.steady_rms_deg = rad_to_deg(std::sqrt(sum_sq / std::max(1, f.steady_sweeps)));
    f.steady_filter_rms_deg = rad_to_deg(std::sqrt(filter_sum_sq / std::max(1, f.steady_sweeps)));
    f.steady_ratio = f.steady_rms_deg / f.single_sigma_deg;
}

void change_and_mixed_figures(const std::vector<SweepRecord>& recs, const std::vector<Knock>& knocks, double sigma,
                              Figures& f) {
    for (std::size_t i = 0; i < recs.size(); ++i) {
        const SweepRecord& r = recs[i];
        if (r.change_detected) {
            ++f.changes;
            const bool knock_before = std::any_of(knocks.begin(), knocks.end(), [&](const Knock& k) {
                return k.sweep <= static_cast<int>(i) && static_cast<int>(i) - k.sweep < 20;
            });
            f.false_changes += knock_before ? 0 : 1;
        }
        if (!r.mixed) continue;
        ++f.mixed;
        char line[320];
        std::snprintf(line, sizeof line, "sweep %zu: knock %+.4f° (%.1fσ) %.0f%% into it: %s%s%s", i,
                      rad_to_deg(r.knock_rad), std::abs(r.knock_rad) / sigma, 100.0 * r.knock_fraction,
                      std::string(daemon::to_string(r.verdict)).c_str(), r.reason.empty() ? "" : ", ",
                      r.reason.substr(0, 120).c_str());
        f.mixed_lines.emplace_back(line);
        if (r.verdict == daemon::BiasVerdict::rejected) {
            (r.reason.rfind("mixed sweep", 0) == 0 ? f.mixed_rejected_as_mixed : f.mixed_rejected_other) += 1;
        } else if (r.verdict == daemon::BiasVerdict::held) {
            ++f.mixed_held;
        } else {
            // Fused: harmless when it measured the α before or after (the change test cannot see
            // a step much below its noise), a part-way value when it is far from both.
            ++f.mixed_fused;
            const double nearest = std::min(std::abs(r.measured_rad - r.truth_start_rad), std::abs(r.measured_rad - r.truth_end_rad));
            f.mixed_fused_max_error_sigma = std::max(f.mixed_fused_max_error_sigma, nearest / sigma);
            f.mixed_part_way += nearest > 3.0 * sigma ? 1 : 0;
        }
    }
    const std::vector<bool> transient = transient_mask(recs.size(), knocks);
    int run = 0;
    for (std::size_t i = 0; i < recs.size(); ++i) {
        const bool off = std::abs(recs[i].applied_rad - recs[i].truth_end_rad) > 3.0 * sigma;
        run = off && !transient[i] ? run + 1 : 0;
        f.longest_off_run = std::max(f.longest_off_run, run);
    }
}

Figures summarise(const RunOptions& o, const std::vector<SweepRecord>& recs, const std::vector<Knock>& knocks) {
    Figures f;
    f.sigma_mm = o.sigma_mm;
    f.sweeps = static_cast<int>(recs.size());
    single_sweep_figures(recs, f);
    steady_state_figures(recs, knocks, f);
    const double sigma = deg_to_rad(f.single_sigma_deg);
    change_and_mixed_figures(recs, knocks, sigma, f);
    const std::vector<double> delays = knock_delays(recs, knocks, sigma);
    f.big_knocks = static_cast<int>(delays.size());
    f.delay_median = percentile(delays, 0.5);
    f.delay_p95 = percentile(delays, 0.95);
    f.delay_max = delays.empty() ? std::nan("") : *std::max_element(delays.begin(), delays.end());
    std::vector<double> cpu;
    for (const SweepRecord& r : recs) cpu.push_back(r.cpu_ms);
    f.cpu_median_ms = percentile(cpu, 0.5);
    f.cpu_p95_ms = percentile(cpu, 0.95);
    f.cpu_max_ms = percentile(cpu, 1.0);
    return f;
}

nlohmann::json to_json(const Figures& f) {
    return {{"sigma_mm", f.sigma_mm},
            {"sweeps", f.sweeps},
            {"single_sweep_sigma_deg", f.single_sigma_deg},
            {"single_sweep_spread_deg", f.single_spread_deg},
            {"steady_state_rms_deg", f.steady_rms_deg},
            {"steady_state_rms_over_single_sigma", f.steady_ratio},
            {"steady_state_filter_rms_deg", f.steady_filter_rms_deg},
            {"steady_state_sweeps", f.steady_sweeps},
            {"change_detections", f.changes},
            {"false_change_detections", f.false_changes},
            {"knocks_of_5_sigma_or_more", f.big_knocks},
            {"detection_delay_sweeps", {{"median", f.delay_median}, {"p95", f.delay_p95}, {"max", f.delay_max}}},
            {"mixed_sweeps",
             {{"total", f.mixed},
              {"rejected_as_mixed", f.mixed_rejected_as_mixed},
              {"rejected_otherwise", f.mixed_rejected_other},
              {"held", f.mixed_held},
              {"fused", f.mixed_fused},
              {"fused_max_error_sigma_from_before_or_after", f.mixed_fused_max_error_sigma},
              {"applied_part_way", f.mixed_part_way},
              {"each", f.mixed_lines}}},
            {"longest_run_beyond_3_sigma_outside_transients", f.longest_off_run},
            {"whole_sweeps_rejected", f.whole_rejected},
            {"cpu_ms_per_sweep", {{"median", f.cpu_median_ms}, {"p95", f.cpu_p95_ms}, {"max", f.cpu_max_ms}}}};
}

void print(const Figures& f) {
    std::printf("\nrange noise %.0f mm, %d sweeps (%.1f h at %.0f°/s)\n", f.sigma_mm, f.sweeps, f.sweeps * kSweepS / 3600.0,
                kPanSpeedDegS);
    std::printf("  single-sweep σ (stage, median)            %.5f°   spread against the truth %.5f°\n",
                f.single_sigma_deg, f.single_spread_deg);
    std::printf("  steady-state RMS(α in use − truth)        %.5f°   = %.3f × single-sweep σ   (filter's α: %.5f°; %d sweeps)\n",
                f.steady_rms_deg, f.steady_ratio, f.steady_filter_rms_deg, f.steady_sweeps);
    std::printf("  change detections                         %d, false (no knock in the 20 sweeps before) %d\n", f.changes,
                f.false_changes);
    std::printf("  knocks >= 5σ: %d; complete sweeps until within 3σ: median %.0f, p95 %.0f, max %.0f\n", f.big_knocks,
                f.delay_median, f.delay_p95, f.delay_max);
    std::printf("  mixed sweeps %d: rejected as mixed %d, rejected otherwise %d, held %d, fused %d (%.1fσ at most from the\n"
                "    nearer of the α before and after), applied part-way (> 3σ from both) %d\n",
                f.mixed, f.mixed_rejected_as_mixed, f.mixed_rejected_other, f.mixed_held, f.mixed_fused,
                f.mixed_fused_max_error_sigma, f.mixed_part_way);
    for (const std::string& line : f.mixed_lines) std::printf("    %s\n", line.c_str());
    std::printf("  longest run |α − truth| > 3σ outside knock transients: %d sweeps\n", f.longest_off_run);
    std::printf("  whole sweeps rejected                     %d\n", f.whole_rejected);
    std::printf("  CPU per sweep (bias stage + controller)   median %.1f ms, p95 %.1f ms, max %.1f ms\n", f.cpu_median_ms,
                f.cpu_p95_ms, f.cpu_max_ms);
}

}  // namespace

int main(int argc, char** argv) {
    RunOptions base;
    std::vector<double> sigmas;
    std::string json_path;
    r2d::cli::App app{"The online α loop over thousands of sweeps against the simulator's truth"};
    app.add_option("--sweeps", base.sweeps, "sweeps per noise level")->check(r2d::cli::range(40, 1000000));
    app.add_option("--sigma", sigmas, "range noise σ in mm (repeatable; default 10 and 30)");
    app.add_option("--knocks", base.knocks, "knocks per run (a third mid-sweep)")->check(r2d::cli::non_negative());
    app.add_option("--seed", base.seed, "seed of the knocks and the sweeps");
    app.add_option("--drift-deg-per-hour", base.drift_deg_per_hour, "slow drift of α");
    app.add_option("--json", json_path, "write the figures as JSON");
    if (const auto exit_code = app.parse(argc, argv)) return *exit_code;
    if (sigmas.empty()) sigmas = {10.0, 30.0};
    if (base.knocks > base.sweeps - 31) {
        std::fprintf(stderr, "--knocks must leave the first 30 sweeps quiet and one knock per sweep at most\n");
        return 2;
    }
    std::mt19937_64 rng(base.seed);
    const std::vector<Knock> knocks = draw_knocks(base, rng);
    std::vector<Figures> figures(sigmas.size());
    std::vector<std::thread> threads;
    for (std::size_t s = 0; s < sigmas.size(); ++s)
        threads.emplace_back([&, s] {
            RunOptions o = base;
            o.sigma_mm = sigmas[s];
            figures[s] = summarise(o, run(o, knocks), knocks);
        });
    for (std::thread& t : threads) t.join();
    std::printf("online_bias_longrun: %d sweeps, %d knocks (log-uniform 0.005°..2°, a third mid-sweep), drift %.3f°/h\n",
                base.sweeps, base.knocks, base.drift_deg_per_hour);
    nlohmann::json out = nlohmann::json::array();
    for (const Figures& f : figures) {
        print(f);
        out.push_back(to_json(f));
    }
    if (!json_path.empty()) {
        std::ofstream file(json_path);
        file << nlohmann::json{{"sweeps", base.sweeps}, {"knocks", base.knocks}, {"seed", base.seed},
                               {"drift_deg_per_hour", base.drift_deg_per_hour}, {"runs", out}}
                    .dump(2)
             << '\n';
        if (!file) {
            std::fprintf(stderr, "cannot write %s\n", json_path.c_str());
            return 1;
        }
    }
    return 0;
}
