// r2dlidard-generator: a systemd generator (systemd.generator(7)) that writes the drop-in
// r2dlidard.service.d/50-network.conf, the service's socket families and IP address allow list
// derived from r2dlidard's configuration (r2d/daemon/sandbox.hpp). systemd runs it at boot and at
// every `systemctl daemon-reload`, before any unit starts and before the network is up.
//
//   r2dlidard-generator NORMAL_DIR [EARLY_DIR LATE_DIR]   (how systemd runs it)
//   r2dlidard-generator --print                           (the drop-in on stdout, to inspect it)
//   options before either: --config FILE (default: the file ExecStart= reads), --hosts FILE
//
// A configuration it cannot read never fails the boot: it writes the strict fallback, says why
// on stderr (which systemd puts in the journal) and exits 0, as it does when a host name is
// refused. Exit 1: the drop-in could not be written; 2: a bad command line.
#include "r2d/daemon/config.hpp"
#include "r2d/daemon/sandbox.hpp"

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

namespace {

#ifndef R2D_GENERATOR_CONFIG
#define R2D_GENERATOR_CONFIG "/etc/r2dlidard/r2dlidard.toml"
#endif

int usage(const char* message) {
    std::fprintf(stderr,
                 "r2dlidard-generator: %s\n"
                 "usage: r2dlidard-generator [--config FILE] [--hosts FILE] (NORMAL_DIR [EARLY_DIR LATE_DIR] | --print)\n",
                 message);
    return 2;
}

bool write_dropin(const std::filesystem::path& dir, const std::string& text) {
    const std::filesystem::path unit_dir = dir / "r2dlidard.service.d";
    std::error_code ec;
    std::filesystem::create_directories(unit_dir, ec);
    const std::filesystem::path file = unit_dir / "50-network.conf";
    std::ofstream out(file, std::ios::trunc);
    out << text;
    out.close();
    if (ec || !out) {
        std::fprintf(stderr, "r2dlidard-generator: cannot write %s%s%s\n", file.c_str(), ec ? ": " : "",
                     ec ? ec.message().c_str() : "");
        return false;
    }
    return true;
}

}  // namespace

int main(int argc, char** argv) {
    using namespace r2d;
    std::string config_path = R2D_GENERATOR_CONFIG;
    std::string hosts_path = "/etc/hosts";
    bool print = false;
    std::vector<std::string> dirs;
    for (int i = 1; i < argc; ++i) {
        const std::string arg = argv[i];
        if ((arg == "--config" || arg == "--hosts") && i + 1 < argc) {
            (arg == "--config" ? config_path : hosts_path) = argv[++i];
        } else if (arg == "--print") {
            print = true;
        } else if (arg.rfind("--", 0) == 0) {
            return usage(("unknown or incomplete option " + arg).c_str());
        } else {
            dirs.push_back(arg);
        }
    }
    if (print == !dirs.empty() || dirs.size() > 3) return usage("give the generator directories or --print");

    daemon::NetworkSandbox sandbox;
    auto loaded = daemon::load_daemon_config(config_path);
    if (!loaded) {
        sandbox = daemon::fallback_network_sandbox(loaded.error().message);
    } else {
        // An unreadable /etc/hosts is an empty one: every host name is then refused, with its reason.
        std::ifstream hosts(hosts_path);
        const std::string hosts_text{std::istreambuf_iterator<char>(hosts), std::istreambuf_iterator<char>()};
        sandbox = daemon::network_sandbox(*loaded, daemon::HostsFile::parse(hosts_text));
    }
    for (const std::string& p : sandbox.problems) std::fprintf(stderr, "r2dlidard-generator: %s\n", p.c_str());
    const std::string text = daemon::render_network_dropin(sandbox, config_path);
    if (print) {
        std::fputs(text.c_str(), stdout);
        return std::fflush(stdout) == 0 ? 0 : 1;
    }
    return write_dropin(dirs.front(), text) ? 0 : 1;
}
