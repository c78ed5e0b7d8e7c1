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
#include "r2d/sim/config.hpp"
#include "r2d/sim/control_client.hpp"
#include "r2d/sim/ptu_control.hpp"
#include "r2d/sim/ptu_server.hpp"
#include "r2d/sim/rig_control.hpp"
#include "r2d/sim/rig_truth.hpp"
#include "r2d/sim/server.hpp"

#include <CLI/CLI.hpp>
#include <boost/asio.hpp>

#include <cerrno>
#include <charconv>
#include <csignal>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <iostream>
#include <vector>

namespace {

constexpr double kDegToRad = 3.14159265358979323846 / 180.0;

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
    spec.pan_speed_rad_per_s = request.speed_deg * kDegToRad;
    spec.travel_rad = request.travel_deg * kDegToRad;
    spec.tilt_rad = request.tilt_deg * kDegToRad;
    spec.scan_period_s = config.device.timing.scan_period_ms / 1000.0;
    if (!request.no_quantise) spec.pan_quantum_rad = config.ptu.device.pan.arcsec_per_position() * kDegToRad / 3600.0;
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

}  // namespace

int main(int argc, char** argv) {
    CLI::App app{"r2dsim: simulated Hokuyo UTM-30LX (SCIP 2.0) over a pty and/or TCP"};
    std::string config_path, pty_link, tcp_spec = "127.0.0.1:10940", control_path, truth_path,
                                        log_level = "info";
    std::optional<std::uint64_t> seed;
    bool no_tcp = false;
    app.add_option("--config", config_path, "TOML configuration (see config/sim/utm30lx-room.toml)");
    app.add_option("--seed", seed, "random seed (overrides the config's seed)");
    app.add_option("--pty", pty_link, "publish a pseudo-terminal at this symlink path");
    app.add_option("--tcp", tcp_spec, "TCP listen address HOST:PORT (port 0 picks a free one)")
        ->capture_default_str();
    app.add_flag("--no-tcp", no_tcp, "do not listen on TCP");
    app.add_option("--control", control_path, "unix control socket path");
    app.add_option("--scan-truth", truth_path, "write one JSON line of ground truth per scan block");
    app.add_option("--log-level", log_level, "trace, debug, info, warn, error, critical, off")
        ->capture_default_str();
    std::string ptu_pty, ptu_tcp, ptu_truth;
    app.add_option("--ptu-pty", ptu_pty, "run the PTU-D48E and publish its pty at this symlink path");
    app.add_option("--ptu-tcp", ptu_tcp, "run the PTU-D48E on TCP HOST:PORT (port 0 picks a free one)");
    app.add_option("--ptu-truth", ptu_truth, "write the PTU's exact trajectory, one JSON line per [ptu] truth_period_ms");
    std::string rig_truth;
    app.add_option("--rig-truth", rig_truth, "write the rig's ground truth (installation, scene, timing) as JSON");
    std::string ctl_socket;
    std::vector<std::string> ctl_words;
    CLI::App* ctl = app.add_subcommand("ctl", "send one request to a running r2dsim's control socket and print the reply");
    ctl->add_option("socket", ctl_socket, "the control socket (r2dsim --control SOCKET)")->required();
    ctl->add_option("request", ctl_words, "the request, e.g. 'corrupt 0.01' or: corrupt 0.01")->required();
    // Everything after SOCKET is the request, even words that look like options ("stall -1").
    ctl->prefix_command();
    SweepRequest sweep_request;
    CLI::App* sweep = app.add_subcommand("sweep", "synthesise one sweep in process and write it as a sweep file");
    sweep->add_option("--out", sweep_request.out, "the sweep file to write")->required();
    sweep->add_option("--speed-deg", sweep_request.speed_deg, "pan speed, deg/s (signed)")
        ->capture_default_str()->check(CLI::Range(-360.0, 360.0));
    sweep->add_option("--travel-deg", sweep_request.travel_deg, "pan travel, deg")
        ->capture_default_str()->check(CLI::Range(1.0, 3600.0));
    sweep->add_option("--tilt-deg", sweep_request.tilt_deg, "commanded tilt, deg")
        ->capture_default_str()->check(CLI::Range(-90.0, 90.0));
    sweep->add_flag("--no-quantise", sweep_request.no_quantise, "report the exact pan angle, not the encoder's");
    sweep->fallthrough();  // --config and --seed of r2dsim itself also work after "sweep"
    try {
        app.parse(argc, argv);
    } catch (const CLI::ParseError& e) {
        const int rc = app.exit(e);
        return rc == 0 ? 0 : 2;
    }
    if (*ctl) {
        for (const std::string& extra : ctl->remaining()) ctl_words.push_back(extra);
        std::string request;
        for (const std::string& w : ctl_words) request += (request.empty() ? "" : " ") + w;
        return static_cast<int>(r2d::sim::send_control_request(ctl_socket, request, std::cout, std::cerr));
    }

    r2d::log::Level level{};
    if (!r2d::log::parse_level(log_level, level)) {
        std::cerr << "r2dsim: --log-level: unknown level '" << log_level << "'\n";
        return 2;
    }
    r2d::log::set_level(level);
    const r2d::log::Logger logger("r2dsim");

    r2d::sim::SimConfig config;
    if (!config_path.empty()) {
        auto loaded = r2d::sim::load_config(config_path);
        if (auto* err = std::get_if<r2d::sim::ConfigError>(&loaded)) {
            std::cerr << "r2dsim: config error: " << err->message << '\n';
            return 2;
        }
        config = std::get<r2d::sim::SimConfig>(std::move(loaded));
    }
    if (seed) config.device.seed = *seed;
    if (*sweep) {
        if (sweep_request.speed_deg == 0.0) {
            std::cerr << "r2dsim sweep: --speed-deg must not be 0\n";
            return 2;
        }
        if (!r2d::sim::Scene(config.room, config.boxes).contains(config.rig.truth.placement.pan_origin_m)) {
            std::cerr << "r2dsim sweep: the rig's pan axis origin (rig.pan_origin_m) is outside the room or inside a box\n";
            return 2;
        }
        return write_synthetic_sweep(config, sweep_request);
    }

    r2d::sim::ServerOptions options;
    if (!no_tcp) {
        std::string host;
        std::uint16_t port = 0;
        if (!parse_host_port(tcp_spec, host, port)) {
            std::cerr << "r2dsim: --tcp: expected HOST:PORT, got '" << tcp_spec << "'\n";
            return 2;
        }
        options.tcp_host = host;
        options.tcp_port = port;
    }
    if (!pty_link.empty()) options.pty_link = pty_link;
    if (!control_path.empty()) options.control_path = control_path;
    if (!truth_path.empty()) options.truth_path = truth_path;
    if (!options.tcp_host && !options.pty_link) {
        std::cerr << "r2dsim: no transport: --no-tcp needs --pty\n";
        return 2;
    }

    const bool ptu_enabled = config.ptu.enabled || !ptu_pty.empty() || !ptu_tcp.empty();
    r2d::sim::PtuServerOptions ptu_options;
    if (ptu_enabled) {
        if (!config.ptu.seed_given) config.ptu.device.seed = r2d::sim::derived_ptu_seed(config.device.seed);
        const std::string spec = !ptu_tcp.empty() ? ptu_tcp : (config.ptu.enabled ? config.ptu.tcp : std::string());
        if (!spec.empty()) {
            std::string host;
            std::uint16_t port = 0;
            if (!parse_host_port(spec, host, port)) {
                std::cerr << "r2dsim: " << (ptu_tcp.empty() ? "[ptu] tcp" : "--ptu-tcp") << ": expected HOST:PORT, got '"
                          << spec << "'\n";
                return 2;
            }
            ptu_options.tcp_host = host;
            ptu_options.tcp_port = port;
        }
        if (!ptu_pty.empty()) ptu_options.pty_link = ptu_pty;
        if (!ptu_truth.empty()) ptu_options.truth_path = ptu_truth;
        ptu_options.truth_period_ms = config.ptu.truth_period_ms;
    } else if (!ptu_truth.empty()) {
        std::cerr << "r2dsim: --ptu-truth needs the PTU (--ptu-pty, --ptu-tcp or [ptu] enabled)\n";
        return 2;
    }
    const bool mounted = r2d::sim::rig_mounted(config, ptu_enabled);
    if (mounted && !ptu_enabled) {
        std::cerr << "r2dsim: [rig] mounted = true needs the PTU (--ptu-pty, --ptu-tcp or [ptu] enabled)\n";
        return 2;
    }
    if (mounted && !r2d::sim::Scene(config.room, config.boxes).contains(config.rig.truth.placement.pan_origin_m)) {
        std::cerr << "r2dsim: the rig's pan axis origin (rig.pan_origin_m) is outside the room or inside a box\n";
        return 2;
    }
    if (!rig_truth.empty()) {
        std::ofstream out(rig_truth, std::ios::trunc);
        out << r2d::sim::rig_truth_json(config, mounted, ptu_enabled) << '\n';
        if (!out.flush()) {
            std::cerr << "r2dsim: --rig-truth: cannot write '" << rig_truth << "'\n";
            return 1;
        }
    }
    r2d::sim::PtuServer* ptu_server = nullptr;
    r2d::sim::RigPose* rig_pose = nullptr;
    // Everything here runs on the one io thread (control socket and devices share `io`), so a
    // `rig set` between two scans needs no lock; RigPose splits a scan at the change itself.
    options.control_hook = [&](std::string_view line, std::int64_t now_ns) -> std::optional<std::string> {
        if (r2d::sim::is_rig_request(line)) {
            r2d::sim::RigChangeHook rewrite_truth;
            if (!rig_truth.empty())
                rewrite_truth = [&](const std::vector<r2d::sim::RigChange>& history) {
                    return replace_file(rig_truth, r2d::sim::rig_truth_json(config, mounted, ptu_enabled, history) + "\n");
                };
            return r2d::sim::handle_rig_control_request(line, rig_pose, now_ns, rewrite_truth);
        }
        if (!r2d::sim::is_ptu_request(line)) return std::nullopt;
        if (!ptu_server) return std::string("error: the PTU is not running (--ptu-pty, --ptu-tcp or [ptu] enabled)");
        return ptu_server->handle_control(line);
    };

    std::signal(SIGPIPE, SIG_IGN);
    try {
        boost::asio::io_context io;
        // Both devices power up at simulated time 0, the instant the UTM's server starts the clock.
        std::optional<r2d::sim::PtuDevice> ptu_device;
        if (ptu_enabled) ptu_device.emplace(config.ptu.device, 0);
        std::shared_ptr<r2d::sim::PoseSource> poses;
        if (mounted) {
            auto rig = std::make_shared<r2d::sim::RigPose>(*ptu_device, config.rig.truth);
            rig_pose = rig.get();
            poses = std::move(rig);
        } else poses = std::make_shared<r2d::sim::StaticPose>(config.sensor_pose);
        r2d::sim::Utm30lxDevice device(config.device, r2d::sim::Scene(config.room, config.boxes), poses);
        r2d::sim::SimServer server(io, device, options);
        std::optional<r2d::sim::PtuServer> ptu;
        if (ptu_enabled) {
            ptu.emplace(io, *ptu_device, ptu_options, server.epoch());
            ptu_server = &*ptu;
        }
        boost::asio::signal_set signals(io, SIGINT, SIGTERM);
        signals.async_wait([&](const boost::system::error_code& ec, int sig) {
            if (ec) return;
            logger.info("signal " + std::to_string(sig) + ": shutting down");
            ptu_server = nullptr;
            rig_pose = nullptr;
            if (ptu) ptu->stop();
            server.stop();
            io.stop();
        });
        const std::string ready = server.ready_line() + (ptu ? ptu->ready_fields() : std::string());
        std::cout << ready << std::endl;
        logger.info(ready);
        io.run();
        ptu_server = nullptr;
        rig_pose = nullptr;
        if (ptu) ptu->stop();
        server.stop();
    } catch (const std::exception& e) {
        std::cerr << "r2dsim: " << e.what() << '\n';
        return 1;
    }
    return 0;
}
