// Pan-angle model phi(t) against the simulator's truth: spawns r2dsim with its PTU-D48E on TCP or
// on its pty, pans continuously at a set speed with position polling over the 9600-baud paced link for N
// seconds, evaluates phi(t) every 1 ms at instants slightly in the past (a ray of a scan being
// assembled) and at "now" (extrapolated past the newest sample), and compares with the truth
// file. Half-way through it tilts to -20° and back (awaited) while the pan spins. Prints RMS / P95 /
// max error in degrees and the mean reported sigma. No pass/fail.
//
//   ptu_pan_model_bench [--link tcp|pty] [--seconds 60] [--speed-deg 20] [--poll-ms 0] [--degree 1]
//                       [--fit-samples 12] [--delay-ms 150] [--sim PATH]
#include "r2d/common/text.hpp"
#include "r2d/common/units.hpp"
#include "r2d/ptu_d48e/driver.hpp"
#include "r2d/transport/serial.hpp"
#include "r2d/transport/tcp.hpp"

#include <boost/asio/io_context.hpp>
#include <boost/asio/steady_timer.hpp>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <string>
#include <sys/wait.h>
#include <unistd.h>
#include <vector>

using namespace r2d;
using namespace r2d::ptu_d48e;
namespace asio = boost::asio;

namespace {

struct Eval {
    std::int64_t t_ns;
    double angle_rad;
    double sigma_rad;
};

struct Truth {
    std::int64_t host_ns;
    double pan_rad;
};

void summarise(const char* what, const std::vector<Eval>& evals, const std::vector<Truth>& truth) {
    std::vector<double> err_deg;
    double sum_sq = 0, sum_sigma = 0, sum_signed = 0;
    std::size_t within_2sigma = 0;
    for (const Eval& e : evals) {
        auto it = std::lower_bound(truth.begin(), truth.end(), e.t_ns, [](const Truth& a, std::int64_t t) { return a.host_ns < t; });
        if (it == truth.begin() || it == truth.end()) continue;
        const Truth& b = *it;
        const Truth& a = *(it - 1);
        const double f = static_cast<double>(e.t_ns - a.host_ns) / static_cast<double>(b.host_ns - a.host_ns);
        const double da = wrap_pi(b.pan_rad - a.pan_rad);
        const double truth_rad = a.pan_rad + f * da;
        const double err = wrap_pi(e.angle_rad - truth_rad);
        const double d = units::rad_to_deg(std::abs(err));
        err_deg.push_back(d);
        sum_sq += d * d;
        sum_signed += units::rad_to_deg(err);
        sum_sigma += units::rad_to_deg(e.sigma_rad);
        if (std::abs(err) <= 2 * e.sigma_rad) ++within_2sigma;
    }
    if (err_deg.empty()) {
        std::printf("%-28s no instants inside the truth\n", what);
        return;
    }
    const std::size_t n = err_deg.size();
    std::sort(err_deg.begin(), err_deg.end());
    std::printf("%-28s n=%zu  RMS %.5f deg  P95 %.5f deg  max %.5f deg  mean error %+.5f deg  mean sigma %.5f deg  "
                "|err|<=2sigma %.1f%%\n",
                what, n, std::sqrt(sum_sq / static_cast<double>(n)), err_deg[std::min(n - 1, n * 95 / 100)], err_deg.back(),
                sum_signed / static_cast<double>(n), sum_sigma / static_cast<double>(n),
                100.0 * static_cast<double>(within_2sigma) / static_cast<double>(n));
}

std::string arg_value(int argc, char** argv, const std::string& name, const std::string& def) {
    for (int i = 1; i + 1 < argc; ++i)
        if (argv[i] == name) return argv[i + 1];
    return def;
}
}  // namespace

int main(int argc, char** argv) {
    for (int i = 1; i < argc; ++i)
        if (std::string(argv[i]) == "--help" || std::string(argv[i]) == "-h") {
            std::puts("ptu_pan_model_bench [--link tcp|pty] [--seconds 60] [--speed-deg 20] [--poll-ms 0] [--degree 1] [--fit-samples 12] "
                      "[--delay-ms 150] [--sim PATH]");
            return 0;
        }
    const double seconds = std::stod(arg_value(argc, argv, "--seconds", "60"));
    const double speed_deg = std::stod(arg_value(argc, argv, "--speed-deg", "20"));
    const int poll_ms = std::stoi(arg_value(argc, argv, "--poll-ms", "0"));
    const int degree = std::stoi(arg_value(argc, argv, "--degree", "1"));
    const int fit_samples = std::stoi(arg_value(argc, argv, "--fit-samples", "12"));
    const int delay_ms = std::stoi(arg_value(argc, argv, "--delay-ms", "150"));
    const std::string sim = arg_value(argc, argv, "--sim", R2DSIM_PATH);
    const std::string truth_path = "/tmp/ptu_pan_model_bench-" + std::to_string(::getpid()) + ".jsonl";
    const std::string link = arg_value(argc, argv, "--link", "tcp");
    if (link != "tcp" && link != "pty") {
        std::fprintf(stderr, "--link: expected tcp or pty, got '%s'\n", link.c_str());
        return 2;
    }
    const bool use_pty = link == "pty";
    const std::string pty_path = "/tmp/ptu_pan_model_bench-" + std::to_string(::getpid()) + ".pty";

    // r2dsim with its stdout on a pipe for the ready line.
    int out_pipe[2];
    if (::pipe(out_pipe) != 0) return 1;
    const pid_t pid = ::fork();
    if (pid == 0) {
        ::dup2(out_pipe[1], 1);
        ::close(out_pipe[0]);
        ::close(out_pipe[1]);
        if (use_pty)
            ::execl(sim.c_str(), sim.c_str(), "--tcp", "127.0.0.1:0", "--ptu-pty", pty_path.c_str(), "--ptu-truth",
                    truth_path.c_str(), "--log-level", "warn", static_cast<char*>(nullptr));
        else
            ::execl(sim.c_str(), sim.c_str(), "--tcp", "127.0.0.1:0", "--ptu-tcp", "127.0.0.1:0", "--ptu-truth",
                    truth_path.c_str(), "--log-level", "warn", static_cast<char*>(nullptr));
        std::perror("exec r2dsim");
        std::_Exit(127);
    }
    ::close(out_pipe[1]);
    std::string line;
    char c;
    while (::read(out_pipe[0], &c, 1) == 1 && c != '\n') line += c;
    const std::string field = use_pty ? "ptu_pty=" : "ptu_tcp=";
    const auto pos = line.find(field);
    if (line.rfind("ready", 0) != 0 || pos == std::string::npos) {
        std::fprintf(stderr, "r2dsim did not print a ready line with %s (got '%s')\n", field.c_str(), line.c_str());
        ::kill(pid, SIGTERM);
        ::waitpid(pid, nullptr, 0);
        return 1;
    }
    std::string endpoint = line.substr(pos + field.size());
    endpoint = endpoint.substr(0, endpoint.find(' '));
    std::unique_ptr<transport::Transport> byte_source;
    asio::io_context io;
    if (use_pty) {
        byte_source = std::make_unique<transport::SerialTransport>(io, endpoint, transport::SerialOptions{9600, true});
    } else {
        const auto hp = r2d::text::parse_host_port(endpoint);
        if (!hp) return 1;
        byte_source = std::make_unique<transport::TcpTransport>(io, hp->host, std::to_string(hp->port));
    }

    DriverOptions o;
    o.poll_period = std::chrono::milliseconds(poll_ms);
    o.request_paced = false;  // r2dsim paces only the unit's output
    o.model.degree = degree;
    o.model.fit_samples = static_cast<std::size_t>(fit_samples);
    PtuDriver driver(io, std::move(byte_source), o);
    driver.start();

    std::vector<Eval> past, now_evals;
    bool spinning = false, tilt_started = false;
    std::string tilt_report = "not run";
    std::int64_t measure_from = 0, end_ns = 0, next_eval = 0;
    asio::steady_timer timer(io);
    std::function<void()> tick = [&] {
        const std::int64_t now = transport::monotonic_now_ns();
        if (!spinning && driver.status().state == State::ready) {
            spinning = true;
            driver.pan_continuous(speed_deg, [&](const CommandResult& r) {
                if (!r.ok()) std::fprintf(stderr, "pan_continuous: %s\n", r.describe().c_str());
            });
            measure_from = now + 3'000'000'000LL;  // after the acceleration ramp
            end_ns = measure_from + static_cast<std::int64_t>(seconds * 1e9);
            next_eval = measure_from;
        }
        if (spinning && !tilt_started && now >= measure_from + static_cast<std::int64_t>(seconds * 0.5e9)) {
            tilt_started = true;
            const std::int64_t t0 = now;
            driver.move_to_deg(Axis::tilt, -20.0, true, [&, t0](const CommandResult& there) {
                const std::int64_t t1 = transport::monotonic_now_ns();
                driver.move_to(Axis::tilt, 0, true, [&, t0, t1, there](const CommandResult& back) {
                    const double s1 = static_cast<double>(t1 - t0) / 1e9;
                    const double s2 = static_cast<double>(transport::monotonic_now_ns() - t1) / 1e9;
                    tilt_report = "to -20 deg: " + std::string(there.ok() ? "ok" : there.describe()) + " in " +
                                  std::to_string(s1) + " s, back to 0: " + (back.ok() ? "ok" : back.describe()) + " in " +
                                  std::to_string(s2) + " s";
                });
            });
        }
        if (spinning && now >= measure_from) {
            // Every 1 ms of host time, `delay_ms` behind now (a ray whose scan has just arrived).
            for (; next_eval <= now - delay_ms * 1'000'000LL && next_eval < end_ns; next_eval += 1'000'000) {
                if (auto e = driver.pan_at(next_eval)) past.push_back({next_eval, e->angle_rad, e->sigma_rad});
            }
            if (now < end_ns)
                if (auto e = driver.pan_at(now)) now_evals.push_back({now, e->angle_rad, e->sigma_rad});
        }
        if (spinning && now >= end_ns + delay_ms * 1'000'000LL + 50'000'000LL) {
            driver.stop();
            io.stop();
            return;
        }
        timer.expires_after(std::chrono::milliseconds(10));
        timer.async_wait([&](const boost::system::error_code& ec) {
            if (!ec) tick();
        });
    };
    tick();
    io.run();
    const Status st = driver.status();
    ::kill(pid, SIGTERM);
    ::waitpid(pid, nullptr, 0);
    ::close(out_pipe[0]);

    std::vector<Truth> truth;
    std::ifstream in(truth_path);
    for (std::string l; std::getline(in, l);) {
        try {
            const auto j = nlohmann::json::parse(l);
            truth.push_back({j.at("host_ns").get<std::int64_t>(), j.at("pan_rad").get<double>()});
        } catch (const std::exception&) {
            break;  // a last line cut short by the stop
        }
    }
    std::remove(truth_path.c_str());

    std::printf("ptu_pan_model_bench: %s link, %.0f s at %.1f deg/s, poll period %d ms, degree %d, %d fit samples, "
                "9600 baud paced replies\n",
                link.c_str(), seconds, speed_deg, poll_ms, degree, fit_samples);
    std::printf("tilt while panning: %s\n", tilt_report.c_str());
    std::printf("polls %llu, samples used %llu, rejected %llu (%.1f samples/s), timeouts %llu, model restarts %llu, "
                "truth lines %zu\n",
                static_cast<unsigned long long>(st.counters.polls), static_cast<unsigned long long>(st.counters.samples_used),
                static_cast<unsigned long long>(st.counters.samples_rejected),
                static_cast<double>(st.counters.samples_used) / (seconds + 3.0),
                static_cast<unsigned long long>(st.counters.timeouts),
                static_cast<unsigned long long>(st.counters.model_restarts), truth.size());
    const std::string past_label = "phi(t) at t = now - " + std::to_string(delay_ms) + " ms";
    summarise(past_label.c_str(), past, truth);
    summarise("phi(now), extrapolated", now_evals, truth);
    return 0;
}
