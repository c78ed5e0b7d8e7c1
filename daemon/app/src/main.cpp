// r2dlidard: the rotating-2D-LIDAR scanner daemon (docs/config.md for its configuration,
// docs/protocol.md for its control socket). Runs in the foreground; under systemd it is a
// Type=notify service (systemd/r2dlidard.service) with the same behaviour.
//
// Exit codes: 0 clean stop (SIGTERM, SIGINT) or a valid --check-config; 2 bad command line;
// 78 (EX_CONFIG) a configuration error; 1 the daemon could not start (e.g. the control socket).
#include "r2d/common/log.hpp"
#include "r2d/daemon/config.hpp"
#include "r2d/daemon/daemon.hpp"
#include "r2d/daemon/notify.hpp"

#include "r2d/common/cli.hpp"
#include <boost/asio/io_context.hpp>
#include <boost/asio/signal_set.hpp>

#include <malloc.h>

#include <csignal>
#include <cstdlib>
#include <cstdio>
#include <iostream>
#include <string>

namespace {

constexpr int kExitConfig = 78;  // sysexits.h EX_CONFIG: systemd shows it as "CONFIG"

}  // namespace

int main(int argc, char** argv) {
    using namespace r2d;
    // Taken first, before anything opens a file descriptor (sd_listen_fds(3)).
    auto activated = daemon::take_listen_fds();
    // A fixed mmap threshold: every block of 1 MiB and more (a sweep's ray arrays, ~6.6 MB each
    // at 20°/s; the bias stage's pair arrays) is its own mapping, returned to the kernel when
    // freed. glibc's default raises the threshold to the size of the largest block freed, after
    // which the next sweep's arrays come from the heap and stay resident once freed: RSS then
    // drifts from ~60 MB to ~85 MB (bench/daemon_bench). Costs one mmap/munmap per array per
    // sweep. An operator's MALLOC_MMAP_THRESHOLD_ wins.
    if (std::getenv("MALLOC_MMAP_THRESHOLD_") == nullptr) ::mallopt(M_MMAP_THRESHOLD, 1 << 20);

    r2d::cli::App app{"r2dlidard: calibrated 3D scanning with a UTM-30LX on a PTU-D48E"};
    std::string config_path = "/etc/r2dlidard/r2dlidard.toml";
    std::string log_level;
    bool check_config = false;
    bool version = false;
    app.add_option("--config,-c", config_path, "configuration file (docs/config.md)")->capture_default_str();
    app.add_flag("--check-config", check_config,
                 "read the configuration, print the effective one as JSON and exit (0: valid, 78: not)");
    app.add_option("--log-level", log_level, "trace, debug, info, warn, error, critical, off (overrides [log] level)");
    app.add_flag("--version", version, "print the release and exit");
    if (const auto exit_code = app.parse(argc, argv)) return *exit_code == 0 ? 0 : 2;  // --help: 0; any usage error: 2 (CLI11's own codes vary)
    if (version) {
        std::printf("r2dlidard %s\n", daemon::kRelease);
        return 0;
    }
    log::Level cli_level = log::Level::info;
    if (!log_level.empty() && !log::parse_level(log_level, cli_level)) {
        std::fprintf(stderr, "r2dlidard: --log-level: unknown level '%s'\n", log_level.c_str());
        return 2;
    }

    auto loaded = daemon::load_daemon_config(config_path);
    if (!loaded) {
        std::fprintf(stderr, "r2dlidard: %s\n", loaded.error().message.c_str());
        return kExitConfig;
    }
    daemon::DaemonConfig config = std::move(*loaded);
    if (!log_level.empty()) config.log.level = cli_level;
    if (check_config) {
        std::cout << daemon::to_json(config).dump(2) << "\n";
        return 0;
    }
    if (!activated) {
        std::fprintf(stderr, "r2dlidard: socket activation: %s\n", activated.error().message.c_str());
        return 1;
    }
    auto& listen_fds = *activated;

    // A client that disconnects while we write must not kill the daemon.
    std::signal(SIGPIPE, SIG_IGN);
    boost::asio::io_context io;
    daemon::Daemon d(io, std::move(config), config_path);
    if (auto started = d.start(listen_fds); !started) {
        std::fprintf(stderr, "r2dlidard: %s\n", started.error().message.c_str());
        return 1;
    }
    // SIGHUP re-arms itself; a second SIGTERM while stopping is ignored (the stop is bounded).
    boost::asio::signal_set signals(io, SIGTERM, SIGINT, SIGHUP);
    std::function<void(const boost::system::error_code&, int)> on_signal;
    on_signal = [&](const boost::system::error_code& ec, int number) {
        if (ec) return;
        if (number == SIGHUP) {
            d.reload();
        } else {
            d.stop([&] {
                signals.cancel();
                io.stop();
            });
        }
        signals.async_wait(on_signal);
    };
    signals.async_wait(on_signal);
    io.run();
    return 0;
}
