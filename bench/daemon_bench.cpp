// r2dlidard under the load it is built for: the real
// r2dsim (config/sim/rig.toml, LIDAR and PTU on TCP), the real r2dlidard on it in capture mode
// (20°/s continuous pan, ME scans, 40 Hz), and one client on its control socket that WATCHes
// scan frames (and, with --sweeps, half-sweep frames too; with --sweeps-connection those come on a
// second connection read by a second thread, as a mapping client that wants low scan latency
// would do it). After a warm-up it measures for
// --seconds and prints:
//   - scans/s delivered to the client (and frames the daemon dropped for it);
//   - the daemon's CPU as % of one core (utime+stime of /proc/<pid>/stat over the window), and
//     r2dsim's for comparison;
//   - the daemon's RSS (VmRSS now and the largest sampled each second, VmHWM = the peak);
//   - latency p50/p99/max: the client's CLOCK_MONOTONIC when a scan's CLOUD payload is complete
//     minus the frame's received_ns, the daemon's CLOCK_MONOTONIC when its read completing that
//     scan's data block returned. Same host, same clock. Not included: the kernel's delivery of
//     the block's last bytes from r2dsim to the daemon's read (microseconds on loopback TCP; on
//     the robot the USB-CDC transfer and the tty layer come before it as well).
//     With --sim-truth the bench bounds that part: r2dsim's --scan-truth gives each block's
//     emit_ns (when the simulated sensor completes the block, ns since r2dsim's epoch) and its
//     --ptu-truth lines give that epoch on CLOCK_MONOTONIC (host_ns - sim_ns), so
//     received_ns - (epoch + emit_ns) is r2dsim's timer lateness + its write + the kernel's
//     loopback delivery + the daemon's wake-up and read: an upper bound of what is left out.
// Figures only, never pass/fail: the machine may be shared, hence the load averages printed.
#include "daemon_rig.hpp"
#include "r2d/client/connection.hpp"
#include "r2d/client/requests.hpp"

#include "r2d/common/cli.hpp"
#include <nlohmann/json.hpp>

#include <fcntl.h>
#include <signal.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <optional>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

namespace {

using namespace std::chrono_literals;

using namespace r2d::bench;

}  // namespace

int main(int argc, char** argv) {
    r2d::cli::App app{"r2dlidard on r2dsim with one client: scans/s, daemon CPU and RSS, scan latency"};
    double seconds = 60.0;
    double warmup_s = 10.0;
    bool sweeps = false;
    bool sweeps_connection = false;
    bool online_bias = true;
    std::string keep_dir;
    bool sim_truth = false;
    app.add_option("--seconds", seconds, "measurement window after the warm-up, s")->check(r2d::cli::range(1.0, 3600.0));
    app.add_option("--warmup", warmup_s, "capture time before the window opens, s")->check(r2d::cli::range(0.0, 600.0));
    app.add_flag("--sweeps", sweeps, "also WATCH half-sweep frames");
    app.add_flag("--sweeps-connection", sweeps_connection,
                 "WATCH half-sweep frames on a second connection, read by its own thread (implies --sweeps)");
    app.add_option("--online-bias", online_bias, "[online_bias] enabled (true|false)");
    app.add_flag("--sim-truth", sim_truth,
                 "r2dsim writes its scan and PTU truth; bound the delivery before the daemon's read with it");
    app.add_option("--keep", keep_dir, "work in this directory and keep its logs (default: a temporary one, removed)");
    if (const auto exit_code = app.parse(argc, argv)) return *exit_code;
    if (sweeps_connection) sweeps = true;

    namespace fs = std::filesystem;
    fs::path dir;
    if (keep_dir.empty()) {
        std::string pattern = (fs::temp_directory_path() / "r2d-daemon-bench-XXXXXX").string();
        if (!::mkdtemp(pattern.data())) {
            std::cerr << "mkdtemp failed\n";
            return 1;
        }
        dir = pattern;
    } else {
        dir = keep_dir;
        fs::create_directories(dir);
    }
    struct Cleanup {
        fs::path dir;
        bool remove;
        ~Cleanup() {
            std::error_code ec;
            if (remove) fs::remove_all(dir, ec);
        }
    } cleanup{dir, keep_dir.empty()};

    std::printf("daemon_bench: build type %s, %u hardware threads, load average at start %s\n", R2D_BUILD_TYPE,
                std::thread::hardware_concurrency(), load_average().c_str());
    std::printf("  setup: r2dsim (config/sim/rig.toml, TCP) + r2dlidard (capture, 20 deg/s, ME, run_at_start never, "
                "online_bias %s), one client watching scans%s%s; warm-up %.0f s, window %.0f s\n",
                online_bias ? "on" : "off", sweeps ? " and sweeps" : "", sweeps_connection ? " (on a second connection)" : "",
                warmup_s, seconds);
    std::fflush(stdout);

    try {
        std::vector<std::string> sim_args{R2DSIM_PATH, "--config", R2D_SOURCE_DIR "/config/sim/rig.toml", "--tcp",
                                          "127.0.0.1:0", "--ptu-tcp", "127.0.0.1:0", "--log-level", "warn"};
        const std::string scan_truth_path = (dir / "scan-truth.jsonl").string();
        const std::string ptu_truth_path = (dir / "ptu-truth.jsonl").string();
        if (sim_truth) {
            for (const char* a : {"--scan-truth", scan_truth_path.c_str(), "--ptu-truth", ptu_truth_path.c_str()}) sim_args.emplace_back(a);
        }
        Child sim(sim_args, true, (dir / "r2dsim.log").string());
        const std::string ready = sim.read_line();
        if (ready.rfind("ready", 0) != 0) throw std::runtime_error("r2dsim printed no ready line (got '" + ready + "'); see its log");
        sim.drain_stdout();

        const std::string socket = (dir / "r2dlidard.sock").string();
        DaemonSettings settings;
        settings.sim_ready_line = ready;
        settings.socket = socket;
        settings.state_directory = (dir / "state").string();
        settings.online_bias = online_bias;
        const std::string config_path = (dir / "r2dlidard.toml").string();
        std::ofstream(config_path) << daemon_config_text(settings);

        // No NOTIFY_SOCKET: the daemon runs in the foreground as without systemd.
        ::unsetenv("NOTIFY_SOCKET");
        Child daemon({R2DLIDARD_PATH, "--config", config_path}, false, (dir / "r2dlidard.log").string());
        std::optional<r2d::client::Connection> client = connect_when_listening(socket);
        if (!client) throw std::runtime_error("cannot connect to r2dlidard at " + socket + "; see its log");

        r2d::client::WatchRequest watch;
        watch.scans = true;
        watch.sweeps = sweeps && !sweeps_connection;
        watch.events = true;
        if (client->request(watch).cls != "WATCH") throw std::runtime_error("WATCH refused");

        // The second connection's frames, counted by its own reader thread.
        std::atomic<std::size_t> second_sweep_frames{0};
        std::atomic<std::uint64_t> second_dropped{0};
        std::atomic<bool> second_stop{false};
        std::thread second_reader;
        if (sweeps_connection) {
            auto second = r2d::client::Connection::connect_unix(socket, 2s);
            r2d::client::WatchRequest w;
            w.sweeps = true;
            if (second.request(w).cls != "WATCH") throw std::runtime_error("WATCH refused on the second connection");
            second_reader = std::thread([&, conn = std::move(second)]() mutable {
                while (!second_stop) {
                    try {
                        const r2d::client::Message m = conn.read(200ms);
                        if (m.cloud) {
                            ++second_sweep_frames;
                            second_dropped = m.cloud->header.dropped;
                        }
                    } catch (const r2d::client::ClientError& e) {
                        if (e.kind() != r2d::client::ClientError::Kind::timeout) break;
                    }
                }
            });
        }
        struct JoinSecond {
            std::atomic<bool>& stop;
            std::thread& t;
            ~JoinSecond() {
                stop = true;
                if (t.joinable()) t.join();
            }
        } join_second{second_stop, second_reader};

        // Warm-up: until the first scan frame, then warmup_s more (the devices connect, the
        // PTU starts its pan, the first sweep's arrays fill).
        const auto deadline_first = std::chrono::steady_clock::now() + 60s;
        for (;;) {
            if (std::chrono::steady_clock::now() > deadline_first) throw std::runtime_error("no scan frame within 60 s; see the logs");
            const r2d::client::Message m = client->read(5s);
            if (m.cls == "CLOUD" && m.cloud->header.kind == r2d::client::CloudKind::scan) break;
        }
        const auto warm_end = std::chrono::steady_clock::now() + std::chrono::duration<double>(warmup_s);
        while (std::chrono::steady_clock::now() < warm_end) (void)client->read(5s);

        const double cpu0 = cpu_seconds(daemon.pid);
        const double sim_cpu0 = cpu_seconds(sim.pid);
        const double self_cpu0 = cpu_seconds(::getpid());
        const std::int64_t t0 = monotonic_ns();
        const std::int64_t t_end = t0 + static_cast<std::int64_t>(seconds * 1e9);
        std::vector<std::int64_t> latency_ns;
        std::vector<std::int64_t> received_in_window_ns;
        std::vector<std::int64_t> arrival_ns;     // the client's clock per latency sample
        std::vector<std::int64_t> sweep_event_ns; // when SWEEP (complete) events arrived
        latency_ns.reserve(static_cast<std::size_t>(seconds * 45.0));
        const std::size_t second_frames0 = second_sweep_frames;
        std::size_t scan_frames = 0, sweep_frames = 0, sweeps_done = 0, bias_events = 0, missing_received = 0;
        std::uint64_t dropped0 = 0, dropped = 0;
        bool dropped_known = false;
        double rss_max_mib = 0.0;
        std::int64_t next_sample = t0;
        std::uint64_t last_seq = 0;
        std::size_t seq_gaps = 0;
        while (monotonic_ns() < t_end) {
            const r2d::client::Message m = client->read(5s);
            const std::int64_t now = monotonic_ns();  // the payload is complete: Connection::read returned it
            if (m.cls == "CLOUD") {
                const r2d::client::CloudHeader& h = m.cloud->header;
                if (!dropped_known) {
                    dropped0 = h.dropped;
                    dropped_known = true;
                }
                dropped = h.dropped;
                if (h.kind == r2d::client::CloudKind::scan) {
                    ++scan_frames;
                    if (last_seq != 0 && h.first_scan != last_seq + 1) ++seq_gaps;
                    last_seq = h.first_scan;
                    if (h.received_ns) {
                        latency_ns.push_back(now - *h.received_ns);
                        arrival_ns.push_back(now);
                        received_in_window_ns.push_back(*h.received_ns);
                    }
                    else ++missing_received;
                } else {
                    ++sweep_frames;
                }
            } else if (m.cls == "SWEEP" && m.json.value("complete", false)) {
                ++sweeps_done;
                sweep_event_ns.push_back(now);
            } else if (m.cls == "BIAS") {
                ++bias_events;
            }
            if (now >= next_sample) {
                rss_max_mib = std::max(rss_max_mib, status_mib(daemon.pid, "VmRSS"));
                next_sample = now + 1'000'000'000;
            }
        }
        const double wall_s = static_cast<double>(monotonic_ns() - t0) * 1e-9;
        if (sweeps_connection) sweep_frames = second_sweep_frames - second_frames0;
        const double cpu = cpu_seconds(daemon.pid) - cpu0;
        const double sim_cpu = cpu_seconds(sim.pid) - sim_cpu0;
        const double self_cpu = cpu_seconds(::getpid()) - self_cpu0;
        const double rss_mib = status_mib(daemon.pid, "VmRSS");
        rss_max_mib = std::max(rss_max_mib, rss_mib);
        const double hwm_mib = status_mib(daemon.pid, "VmHWM");

        std::printf("  window %.1f s: %zu scan frames = %.2f scans/s delivered (%zu sequence gaps), %zu sweep frames, "
                    "%zu complete 360 deg sweeps, %zu BIAS decisions; frames dropped for this client %llu\n",
                    wall_s, scan_frames, static_cast<double>(scan_frames) / wall_s, seq_gaps, sweep_frames, sweeps_done,
                    bias_events, static_cast<unsigned long long>(dropped - dropped0));
        std::printf("  r2dlidard CPU: %.2f %% of one core (utime+stime %.2f s over %.1f s); r2dsim %.2f %%, this client %.2f %%\n",
                    100.0 * cpu / wall_s, cpu, wall_s, 100.0 * sim_cpu / wall_s, 100.0 * self_cpu / wall_s);
        std::printf("  r2dlidard RSS: VmRSS %.1f MiB at the end, %.1f MiB the largest sampled (1 Hz); VmHWM (peak) %.1f MiB\n",
                    rss_mib, rss_max_mib, hwm_mib);
        std::printf("  latency, the daemon's read completing a scan's block (received_ns) -> its CLOUD payload complete at the "
                    "client, CLOCK_MONOTONIC, %zu scans: p50 %.3f ms, p99 %.3f ms, max %.3f ms%s\n",
                    latency_ns.size(), percentile_ms(latency_ns, 0.50), percentile_ms(latency_ns, 0.99),
                    latency_ns.empty() ? std::nan("") : static_cast<double>(*std::max_element(latency_ns.begin(), latency_ns.end())) * 1e-6,
                    missing_received ? " (some scan frames had no received_ns)" : "");
        {
            // Where the slow frames are: their time after the last sweep's end (the bias stage
            // and the state file's write follow it).
            std::vector<std::size_t> order(latency_ns.size());
            for (std::size_t i = 0; i < order.size(); ++i) order[i] = i;
            std::sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return latency_ns[a] > latency_ns[b]; });
            std::size_t within_2s = 0;
            const std::size_t worst = std::min<std::size_t>(order.size(), std::max<std::size_t>(1, latency_ns.size() / 100));
            std::printf("    the slowest 1%% (%zu frames): ", worst);
            for (std::size_t r = 0; r < worst; ++r) {
                const std::size_t i = order[r];
                const auto it = std::upper_bound(sweep_event_ns.begin(), sweep_event_ns.end(), arrival_ns[i]);
                const bool near_sweep_end = it != sweep_event_ns.begin() && arrival_ns[i] - *(it - 1) < 2'000'000'000;
                if (near_sweep_end) ++within_2s;
                if (r < 8)
                    std::printf("%.1f ms at t=%.1f s%s; ", static_cast<double>(latency_ns[i]) * 1e-6,
                                static_cast<double>(arrival_ns[i] - t0) * 1e-9,
                                near_sweep_end ? (" (" + std::to_string((arrival_ns[i] - *(it - 1)) / 1'000'000) + " ms after a SWEEP)").c_str() : "");
            }
            std::printf("\n    %zu of them within 2 s after a 360 deg sweep's end (SWEEP event at t=", within_2s);
            for (const std::int64_t e : sweep_event_ns) std::printf("%.1f ", static_cast<double>(e - t0) * 1e-9);
            std::printf("s)\n");
        }
        std::printf("    not included: the kernel's delivery of the block's last bytes before the daemon's read returned "
                    "(loopback TCP here: microseconds)\n");
        if (sim_truth) {
            // The epoch from any PTU truth line, then every block's emission on CLOCK_MONOTONIC.
            std::optional<std::int64_t> epoch_ns;
            {
                std::ifstream in(ptu_truth_path);
                std::string line;
                if (std::getline(in, line)) {
                    const nlohmann::json j = nlohmann::json::parse(line);
                    epoch_ns = j.at("host_ns").get<std::int64_t>() - j.at("sim_ns").get<std::int64_t>();
                }
            }
            std::vector<std::int64_t> emit_host_ns;
            {
                std::ifstream in(scan_truth_path);
                std::string line;
                while (epoch_ns && std::getline(in, line)) {
                    if (line.empty()) continue;
                    try {
                        emit_host_ns.push_back(*epoch_ns + nlohmann::json::parse(line).at("emit_ns").get<std::int64_t>());
                    } catch (const nlohmann::json::exception&) {
                        break;  // the last line, still being written
                    }
                }
            }
            std::sort(emit_host_ns.begin(), emit_host_ns.end());
            // Each read completion belongs to the last block emitted before it (blocks are 25 ms
            // apart, the delivery far shorter; a gap beyond one period means a lost match).
            std::vector<std::int64_t> before_read_ns;
            std::size_t unmatched = 0;
            for (const std::int64_t r : received_in_window_ns) {
                const auto it = std::upper_bound(emit_host_ns.begin(), emit_host_ns.end(), r);
                if (it == emit_host_ns.begin() || r - *(it - 1) > 25'000'000) {
                    ++unmatched;
                    continue;
                }
                before_read_ns.push_back(r - *(it - 1));
            }
            if (!epoch_ns || before_read_ns.empty()) {
                std::printf("    --sim-truth: no usable truth (%zu scan truth lines)\n", emit_host_ns.size());
            } else {
                std::printf("    bound of the part left out, r2dsim's scheduled emission of the block -> the daemon's read returned "
                            "(%zu scans, %zu unmatched): p50 %.3f ms, p99 %.3f ms, max %.3f ms\n",
                            before_read_ns.size(), unmatched, percentile_ms(before_read_ns, 0.50), percentile_ms(before_read_ns, 0.99),
                            static_cast<double>(*std::max_element(before_read_ns.begin(), before_read_ns.end())) * 1e-6);
            }
        }
        if (sweeps_connection)
            std::printf("  second connection: %zu sweep frames in the window, %llu frames dropped for it since it connected\n",
                        sweep_frames, static_cast<unsigned long long>(second_dropped.load()));
        second_stop = true;
        if (second_reader.joinable()) second_reader.join();
        client.reset();
        const int status = daemon.stop();
        std::printf("  r2dlidard stopped: %s; load average at the end %s\n",
                    WIFEXITED(status) ? ("exit " + std::to_string(WEXITSTATUS(status))).c_str() : "killed", load_average().c_str());
        if (!keep_dir.empty()) std::printf("  logs in %s\n", dir.c_str());
        sim.stop();
    } catch (const std::exception& e) {
        std::fprintf(stderr, "daemon_bench: %s (logs in %s%s)\n", e.what(), dir.c_str(), keep_dir.empty() ? ", removed; use --keep DIR" : "");
        return 1;
    }
    return 0;
}
