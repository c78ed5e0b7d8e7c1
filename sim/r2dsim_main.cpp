// r2dsim: the simulated UTM-30LX as a program.
//
//   r2dsim [--config FILE.toml] [--seed N] [--pty LINK] [--tcp HOST:PORT] [--no-tcp]
//          [--control SOCKET] [--scan-truth FILE] [--log-level L]
//          [--ptu-pty LINK] [--ptu-tcp HOST:PORT] [--ptu-truth FILE] [--rig-truth FILE]
//   r2dsim ctl SOCKET REQUEST...
//   r2dsim sweep --out FILE [--config FILE.toml] [--seed N] [--speed-deg 20] [--travel-deg 360]
//                [--tilt-deg 0] [--no-quantise]
//
// The PTU-D48E runs beside the UTM-30LX on the same clock when --ptu-pty, --ptu-tcp or the
// config's `[ptu] enabled = true` asks for it (then also on `[ptu] tcp`, 127.0.0.1:4000 by
// default); the ready line then ends with ptu_tcp=HOST:PORT and/or ptu_pty=LINK. With the PTU the
// LIDAR is mounted on it (`[rig]`, see config/sim/rig.toml): every beam is fired from the pose the
// PTU has at that beam's instant. --rig-truth writes the installation, the scene and the timing;
// the control socket's `rig set` changes the installation mid-run and rewrites that file with
// the history of installations (sim/README.md).
//
// Prints one line "ready tcp=HOST:PORT pty=LINK control=SOCKET" (enabled transports only) to
// stdout once everything listens. Exit codes: 0 after SIGINT/SIGTERM, 1 on a runtime failure
// (cannot listen, cannot create the pty), 2 on a usage or configuration error.
//
// `ctl` is the control client: it joins REQUEST's words with spaces, sends them as one line to
// the control socket, prints the reply line and exits 0 on "ok...", 1 on "error: ..." or when
// the socket cannot be reached, 2 on a usage error.
//
// `sweep` synthesises one sweep in process (no devices, no real time): the config's rig, room and
// range model, a constant pan speed, every ray cast at its own instant, the pan angle per ray as the
// PTU's encoder reports it (its resolution; --no-quantise: exact), and writes it as a sweep file
// (docs/sweep-file.md) with the installation as its truth, for r2dcalib. Exit 0, 1 when the file
// cannot be written, 2 on a usage or configuration error.
#include "r2d/calib/sweep_file.hpp"
#include "r2d/common/log.hpp"
#include "r2d/common/units.hpp"
#include "r2d/sim/config.hpp"
#include "r2d/sim/control_client.hpp"
#include "r2d/sim/ptu_control.hpp"
#include "r2d/sim/ptu_server.hpp"
#include "r2d/sim/rig_control.hpp"
#include "r2d/sim/rig_truth.hpp"
#include "r2d/sim/server.hpp"

#include "r2d/common/cli.hpp"
#include <boost/asio.hpp>

#include <sched.h>
#include <sys/resource.h>

#include <cerrno>
#include <charconv>
#include <csignal>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <iostream>
#include <vector>

namespace {

struct SweepRequest {
    std::string out;
    double speed_deg = 20.0;
    double travel_deg = 360.0;
    double tilt_deg = 0.0;
    bool no_quantise = false;
};

int write_synthetic_sweep(const r2d::sim::SimConfig& config, const SweepRequest& request) {
    r2d::sim::SweepSpec spec;
    spec.rig = config.rig.truth;
    spec.range = config.device.range;
    spec.pan_speed_rad_per_s = r2d::units::deg_to_rad(request.speed_deg);
    spec.travel_rad = r2d::units::deg_to_rad(request.travel_deg);
    spec.tilt_rad = r2d::units::deg_to_rad(request.tilt_deg);
    spec.scan_period_s = r2d::sim::true_scan_period_ms(config.device.timing) / 1000.0;
    if (!request.no_quantise) spec.pan_quantum_rad = r2d::units::arcsec_to_rad(config.ptu.device.pan.arcsec_per_position());
    spec.seed = config.device.seed;
    const r2d::sim::Scene scene(config.room, config.boxes);
    const r2d::calib::Sweep sweep = r2d::sim::synthesize_sweep(scene, spec);
    r2d::calib::SweepFileMeta meta;
    meta.source = "r2dsim sweep";
    meta.device = config.device.identity.serial;
    meta.truth = config.rig.truth.installation;
    meta.notes.emplace_back("seed", std::to_string(config.device.seed));
    meta.notes.emplace_back("pan_speed_deg_per_s", std::to_string(request.speed_deg));
    meta.notes.emplace_back("range_sigma_mm", std::to_string(config.device.range.sigma_mm));
    std::ofstream out(request.out, std::ios::binary | std::ios::trunc);
    if (!out) {
        std::cerr << "r2dsim sweep: cannot create '" << request.out << "'\n";
        return 1;
    }
    try {
        r2d::calib::write_sweep(out, sweep, meta);
        out.flush();
        if (!out) throw std::runtime_error("write error");
    } catch (const std::exception& e) {
        std::cerr << "r2dsim sweep: '" << request.out << "': " << e.what() << '\n';
        return 1;
    }
    std::cout << "wrote " << request.out << ": " << sweep.scan_count() << " scans, " << sweep.ray_count() << " rays\n";
    return 0;
}

bool parse_host_port(const std::string& text, std::string& host, std::uint16_t& port) {
    const auto colon = text.rfind(':');
    if (colon == std::string::npos || colon == 0) return false;
    host = text.substr(0, colon);
    const std::string p = text.substr(colon + 1);
    unsigned v = 0;
    const auto [end, ec] = std::from_chars(p.data(), p.data() + p.size(), v);
    if (p.empty() || ec != std::errc{} || end != p.data() + p.size() || v > 65535) return false;
    port = static_cast<std::uint16_t>(v);
    return true;
}

/// Replaces `path` by `text` through a temporary file and a rename, so that a reader sees the
/// old document or the new one, never a mix. Returns an error text, empty on success.
std::string replace_file(const std::string& path, const std::string& text) {
    const std::string tmp = path + ".tmp";
    {
        std::ofstream out(tmp, std::ios::trunc);
        out << text;
        if (!out.flush()) return "cannot write '" + tmp + "'";
    }
    if (std::rename(tmp.c_str(), path.c_str()) != 0) {
        const std::string why = std::strerror(errno);
        std::remove(tmp.c_str());
        return "cannot replace '" + path + "': " + why;
    }
    return {};
}

/// The command line: r2dsim itself and its two subcommands.
struct CommandLine {
    std::string config_path, pty_link, tcp_spec = "127.0.0.1:10940", control_path, truth_path, log_level = "info";
    std::optional<std::uint64_t> seed;
    bool no_tcp = false;
    std::string ptu_pty, ptu_tcp, ptu_truth, rig_truth;
    int realtime_priority = 0;
    std::string ctl_socket;
    std::vector<std::string> ctl_words;
    SweepRequest sweep_request;
    r2d::cli::App* ctl = nullptr;
    r2d::cli::App* sweep = nullptr;
};

void add_options(r2d::cli::App& app, CommandLine& c) {
    app.add_option("--config", c.config_path, "TOML configuration (see config/sim/utm30lx-room.toml)");
    app.add_option("--seed", c.seed, "random seed (overrides the config's seed)");
    app.add_option("--pty", c.pty_link, "publish a pseudo-terminal at this symlink path");
    app.add_option("--tcp", c.tcp_spec, "TCP listen address HOST:PORT (port 0 picks a free one)")
        ->capture_default_str();
    app.add_flag("--no-tcp", c.no_tcp, "do not listen on TCP");
    app.add_option("--control", c.control_path, "unix control socket path");
    app.add_option("--scan-truth", c.truth_path, "write one JSON line of ground truth per scan block");
    app.add_option("--log-level", c.log_level, "trace, debug, info, warn, error, critical, off")
        ->capture_default_str();
    app.add_option("--ptu-pty", c.ptu_pty, "run the PTU-D48E and publish its pty at this symlink path");
    app.add_option("--ptu-tcp", c.ptu_tcp, "run the PTU-D48E on TCP HOST:PORT (port 0 picks a free one)");
    app.add_option("--ptu-truth", c.ptu_truth, "write the PTU's exact trajectory, one JSON line per [ptu] truth_period_ms");
    app.add_option("--realtime", c.realtime_priority,
                   "run at SCHED_FIFO priority N (1-99), else at nice -10; 0: normal priority")
        ->check(r2d::cli::range(0, 99));
    app.add_option("--rig-truth", c.rig_truth, "write the rig's ground truth (installation, scene, timing) as JSON");
    c.ctl = app.add_subcommand("ctl", "send one request to a running r2dsim's control socket and print the reply");
    c.ctl->add_option("socket", c.ctl_socket, "the control socket (r2dsim --control SOCKET)")->required();
    c.ctl->add_option("request", c.ctl_words, "the request, e.g. 'corrupt 0.01' or: corrupt 0.01")->required();
    // Everything after SOCKET is the request, even words that look like options ("stall -1").
    c.ctl->prefix_command();
    SweepRequest& r = c.sweep_request;
    c.sweep = app.add_subcommand("sweep", "synthesise one sweep in process and write it as a sweep file");
    c.sweep->add_option("--out", r.out, "the sweep file to write")->required();
    c.sweep->add_option("--speed-deg", r.speed_deg, "pan speed, deg/s (signed)")
        ->capture_default_str()->check(r2d::cli::range(-360.0, 360.0));
    c.sweep->add_option("--travel-deg", r.travel_deg, "pan travel, deg")
        ->capture_default_str()->check(r2d::cli::range(1.0, 3600.0));
    c.sweep->add_option("--tilt-deg", r.tilt_deg, "commanded tilt, deg")
        ->capture_default_str()->check(r2d::cli::range(-90.0, 90.0));
    c.sweep->add_flag("--no-quantise", r.no_quantise, "report the exact pan angle, not the encoder's");
    c.sweep->fallthrough();  // --config and --seed of r2dsim itself also work after "sweep"
}

int run_ctl(CommandLine& c) {
    for (const std::string& extra : c.ctl->remaining()) c.ctl_words.push_back(extra);
    std::string request;
    for (const std::string& w : c.ctl_words) request += (request.empty() ? "" : " ") + w;
    return static_cast<int>(r2d::sim::send_control_request(c.ctl_socket, request, std::cout, std::cerr));
}

int run_sweep(const r2d::sim::SimConfig& config, const SweepRequest& request) {
    if (request.speed_deg == 0.0) {
        std::cerr << "r2dsim sweep: --speed-deg must not be 0\n";
        return 2;
    }
    if (!r2d::sim::Scene(config.room, config.boxes).contains(config.rig.truth.placement.pan_origin_m)) {
        std::cerr << "r2dsim sweep: the rig's pan axis origin (rig.pan_origin_m) is outside the room or inside a box\n";
        return 2;
    }
    return write_synthetic_sweep(config, request);
}

/// What the simulator's run needs, from the command line and the configuration. The control hook
/// reaches the running devices through it: everything runs on the one io thread.
struct Run {
    r2d::sim::SimConfig config;
    r2d::sim::ServerOptions options;
    r2d::sim::PtuServerOptions ptu_options;
    bool ptu_enabled = false;
    bool mounted = false;
    std::string rig_truth;
    r2d::sim::PtuServer* ptu_server = nullptr;
    r2d::sim::RigPose* rig_pose = nullptr;
};

/// The UTM-30LX's transports; an exit code when the command line is unusable.
std::optional<int> utm_options(const CommandLine& c, r2d::sim::ServerOptions& options) {
    if (!c.no_tcp) {
        std::string host;
        std::uint16_t port = 0;
        if (!parse_host_port(c.tcp_spec, host, port)) {
            std::cerr << "r2dsim: --tcp: expected HOST:PORT, got '" << c.tcp_spec << "'\n";
            return 2;
        }
        options.tcp_host = host;
        options.tcp_port = port;
    }
    if (!c.pty_link.empty()) options.pty_link = c.pty_link;
    if (!c.control_path.empty()) options.control_path = c.control_path;
    if (!c.truth_path.empty()) options.truth_path = c.truth_path;
    if (!options.tcp_host && !options.pty_link) {
        std::cerr << "r2dsim: no transport: --no-tcp needs --pty\n";
        return 2;
    }
    return std::nullopt;
}

/// Whether the PTU runs, and its transports; an exit code when the command line is unusable.
std::optional<int> ptu_options(const CommandLine& c, Run& run) {
    run.ptu_enabled = run.config.ptu.enabled || !c.ptu_pty.empty() || !c.ptu_tcp.empty();
    if (!run.ptu_enabled) {
        if (c.ptu_truth.empty()) return std::nullopt;
        std::cerr << "r2dsim: --ptu-truth needs the PTU (--ptu-pty, --ptu-tcp or [ptu] enabled)\n";
        return 2;
    }
    r2d::sim::SimConfig& config = run.config;
    if (!config.ptu.seed_given) config.ptu.device.seed = r2d::sim::derived_ptu_seed(config.device.seed);
    const std::string spec = !c.ptu_tcp.empty() ? c.ptu_tcp : (config.ptu.enabled ? config.ptu.tcp : std::string());
    if (!spec.empty()) {
        std::string host;
        std::uint16_t port = 0;
        if (!parse_host_port(spec, host, port)) {
            std::cerr << "r2dsim: " << (c.ptu_tcp.empty() ? "[ptu] tcp" : "--ptu-tcp") << ": expected HOST:PORT, got '"
                      << spec << "'\n";
            return 2;
        }
        run.ptu_options.tcp_host = host;
        run.ptu_options.tcp_port = port;
    }
    if (!c.ptu_pty.empty()) run.ptu_options.pty_link = c.ptu_pty;
    if (!c.ptu_truth.empty()) run.ptu_options.truth_path = c.ptu_truth;
    run.ptu_options.truth_period_ms = config.ptu.truth_period_ms;
    return std::nullopt;
}

/// The rig: mounted on the PTU or not, and its truth file written; an exit code on failure.
std::optional<int> prepare_rig(Run& run) {
    const r2d::sim::SimConfig& config = run.config;
    run.mounted = r2d::sim::rig_mounted(config, run.ptu_enabled);
    if (run.mounted && !run.ptu_enabled) {
        std::cerr << "r2dsim: [rig] mounted = true needs the PTU (--ptu-pty, --ptu-tcp or [ptu] enabled)\n";
        return 2;
    }
    if (run.mounted && !r2d::sim::Scene(config.room, config.boxes).contains(config.rig.truth.placement.pan_origin_m)) {
        std::cerr << "r2dsim: the rig's pan axis origin (rig.pan_origin_m) is outside the room or inside a box\n";
        return 2;
    }
    if (!run.rig_truth.empty()) {
        std::ofstream out(run.rig_truth, std::ios::trunc);
        out << r2d::sim::rig_truth_json(config, run.mounted, run.ptu_enabled) << '\n';
        if (!out.flush()) {
            std::cerr << "r2dsim: --rig-truth: cannot write '" << run.rig_truth << "'\n";
            return 1;
        }
    }
    return std::nullopt;
}

/// The control socket's requests beyond the UTM-30LX's own: `rig ...` and the PTU's.
void add_control_hook(Run& run) {
    // Everything here runs on the one io thread (control socket and devices share `io`), so a
    // `rig set` between two scans needs no lock; RigPose splits a scan at the change itself.
    run.options.control_hook = [&run](std::string_view line, std::int64_t now_ns) -> std::optional<std::string> {
        if (r2d::sim::is_rig_request(line)) {
            r2d::sim::RigChangeHook rewrite_truth;
            if (!run.rig_truth.empty())
                rewrite_truth = [&run](const std::vector<r2d::sim::RigChange>& history) {
                    return replace_file(run.rig_truth,
                                        r2d::sim::rig_truth_json(run.config, run.mounted, run.ptu_enabled, history) + "\n");
                };
            return r2d::sim::handle_rig_control_request(line, run.rig_pose, now_ns, rewrite_truth);
        }
        if (!r2d::sim::is_ptu_request(line)) return std::nullopt;
        if (!run.ptu_server) return std::string("error: the PTU is not running (--ptu-pty, --ptu-tcp or [ptu] enabled)");
        return run.ptu_server->handle_control(line);
    };
}

/// Raises r2dsim's scheduling priority (before any thread starts, so that every thread inherits
/// it): the two devices it stands for have processors of their own, and a loaded host must not
/// starve it into faults nobody injected. SCHED_FIFO needs CAP_SYS_NICE or an RLIMIT_RTPRIO; nice
/// -10 is the fallback. Returns what it got, as the ready line's `priority` field.
std::string raise_priority(int fifo_priority, const r2d::log::Logger& logger) {
    if (fifo_priority <= 0) return "normal";
    const sched_param fifo{fifo_priority};
    if (::sched_setscheduler(0, SCHED_FIFO, &fifo) == 0) return "fifo:" + std::to_string(fifo_priority);
    const std::string why = std::strerror(errno);
    if (::setpriority(PRIO_PROCESS, 0, -10) == 0) {
        logger.warn("--realtime: SCHED_FIFO refused (" + why + "), running at nice -10");
        return "nice:-10";
    }
    logger.warn("--realtime: SCHED_FIFO refused (" + why + "), nice -10 too (" + std::strerror(errno) +
                "): running at normal priority");
    return "normal";
}

/// Both devices and their servers on one io_context until SIGINT or SIGTERM; the exit code.
int serve(Run& run, const std::string& priority, const r2d::log::Logger& logger) {
    const r2d::sim::SimConfig& config = run.config;
    try {
        boost::asio::io_context io;
        // Both devices power up at simulated time 0, the instant the UTM's server starts the clock.
        std::optional<r2d::sim::PtuDevice> ptu_device;
        if (run.ptu_enabled) ptu_device.emplace(config.ptu.device, 0);
        std::shared_ptr<r2d::sim::PoseSource> poses;
        if (run.mounted) {
            auto rig = std::make_shared<r2d::sim::RigPose>(*ptu_device, config.rig.truth);
            run.rig_pose = rig.get();
            poses = std::move(rig);
        } else poses = std::make_shared<r2d::sim::StaticPose>(config.sensor_pose);
        r2d::sim::Utm30lxDevice device(config.device, r2d::sim::Scene(config.room, config.boxes), poses);
        r2d::sim::SimServer server(io, device, run.options);
        std::optional<r2d::sim::PtuServer> ptu;
        if (run.ptu_enabled) {
            ptu.emplace(io, *ptu_device, run.ptu_options, server.epoch());
            run.ptu_server = &*ptu;
        }
        const auto stop = [&] {
            run.ptu_server = nullptr;
            run.rig_pose = nullptr;
            if (ptu) ptu->stop();
            server.stop();
        };
        boost::asio::signal_set signals(io, SIGINT, SIGTERM);
        signals.async_wait([&](const boost::system::error_code& ec, int sig) {
            if (ec) return;
            logger.info("signal " + std::to_string(sig) + ": shutting down");
            stop();
            io.stop();
        });
        const std::string ready =
            server.ready_line() + (ptu ? ptu->ready_fields() : std::string()) + " priority=" + priority;
        std::cout << ready << std::endl;
        logger.info(ready);
        io.run();
        stop();
    } catch (const std::exception& e) {
        std::cerr << "r2dsim: " << e.what() << '\n';
        return 1;
    }
    return 0;
}

/// The configuration file (or the defaults) with --seed applied; an exit code on failure.
std::optional<int> load(const CommandLine& c, r2d::sim::SimConfig& config) {
    if (!c.config_path.empty()) {
        auto loaded = r2d::sim::load_config(c.config_path);
        if (!loaded) {
            std::cerr << "r2dsim: config error: " << loaded.error().message << '\n';
            return 2;
        }
        config = std::move(*loaded);
    }
    if (c.seed) config.device.seed = *c.seed;
    return std::nullopt;
}

}  // namespace

int main(int argc, char** argv) {
    r2d::cli::App app{"r2dsim: simulated Hokuyo UTM-30LX (SCIP 2.0) over a pty and/or TCP"};
    CommandLine c;
    add_options(app, c);
    if (const auto exit_code = app.parse(argc, argv)) return *exit_code == 0 ? 0 : 2;
    if (*c.ctl) return run_ctl(c);

    r2d::log::Level level{};
    if (!r2d::log::parse_level(c.log_level, level)) {
        std::cerr << "r2dsim: --log-level: unknown level '" << c.log_level << "'\n";
        return 2;
    }
    r2d::log::set_level(level);
    const r2d::log::Logger logger("r2dsim");

    Run run;
    if (auto rc = load(c, run.config)) return *rc;
    if (*c.sweep) return run_sweep(run.config, c.sweep_request);
    run.rig_truth = c.rig_truth;
    if (auto rc = utm_options(c, run.options)) return *rc;
    if (auto rc = ptu_options(c, run)) return *rc;
    if (auto rc = prepare_rig(run)) return *rc;
    add_control_hook(run);
    std::signal(SIGPIPE, SIG_IGN);
    return serve(run, raise_priority(c.realtime_priority, logger), logger);
}
