// Peak memory of `r2dctl record`: an in-process control server publishes UTM-30LX-sized scan
// frames (1081 points, all fields) at 40 Hz while an r2dctl binary records them for S seconds;
// prints the child's peak RSS (getrusage of the waited child), the points it wrote and the file
// size. Give --r2dctl to compare two builds (e.g. before and after streaming). Figures only.
//
//   record_rss_bench [--r2dctl PATH] [--seconds 60] [--ascii] [--format ply|pcd]
#include "quiet_backend.hpp"
#include "r2d/daemon/cloud.hpp"
#include "r2d/daemon/control_server.hpp"
#include "r2d/daemon/notify.hpp"

#include <boost/asio/executor_work_guard.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/post.hpp>

#include "r2d/common/cli.hpp"

#include <fcntl.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <future>
#include <memory>
#include <string>
#include <thread>
#include <vector>

namespace {

namespace asio = boost::asio;
using Clock = std::chrono::steady_clock;

using r2d::bench::QuietBackend;

r2d::daemon::CloudFramePtr scan_frame(std::uint64_t seq) {
    auto f = std::make_shared<r2d::daemon::CloudFrame>();
    f->kind = r2d::daemon::CloudKind::scan;
    f->first_scan = f->last_scan = seq;
    f->stamp_ns = static_cast<std::int64_t>(seq) * 25'000'000;
    f->points.resize(1081);
    for (std::size_t i = 0; i < f->points.size(); ++i) {
        auto& p = f->points[i];
        p.x_m = static_cast<float>(i) * 0.01F;
        p.y_m = static_cast<float>(seq);
        p.z_m = 1.0F;
        p.intensity = 1000.0F;
        p.t_s = static_cast<float>(i) * 25e-6F;
        p.scan = static_cast<std::uint32_t>(seq);
        p.beam = static_cast<std::uint16_t>(i);
    }
    return f;
}

}  // namespace

int main(int argc, char** argv) {
    r2d::cli::App app("peak RSS of r2dctl record at 40 Hz x 1081 points");
    std::string r2dctl = R2DCTL_PATH;
    double seconds = 60.0;
    bool ascii = false;
    std::string format = "ply";
    app.add_option("--r2dctl", r2dctl, "the r2dctl binary to measure")->capture_default_str();
    app.add_option("--seconds", seconds, "recording length")->check(r2d::cli::positive())->capture_default_str();
    app.add_flag("--ascii", ascii, "record ASCII");
    app.add_option("--format", format, "ply or pcd")->check(r2d::cli::one_of({"ply", "pcd"}));
    if (const auto exit_code = app.parse(argc, argv)) return *exit_code;

    const auto dir = std::filesystem::temp_directory_path() / ("r2d-record-bench-" + std::to_string(::getpid()));
    std::filesystem::create_directories(dir);
    const std::string socket_path = (dir / "s.sock").string();
    const std::string output = (dir / ("out." + format)).string();
    asio::io_context io;
    auto guard = asio::make_work_guard(io);
    QuietBackend backend;
    auto server = std::make_unique<r2d::daemon::ControlServer>(io, backend);
    std::vector<r2d::daemon::ListenFd> none;
    auto opened = r2d::daemon::open_unix_listener(none, "control", socket_path, 0600);
    if (!opened) {
        std::fprintf(stderr, "%s\n", opened.error().message.c_str());
        return 1;
    }
    auto listener = std::move(*opened);
    if (auto adopted = server->listen_unix_fd(::fcntl(listener.fd(), F_DUPFD_CLOEXEC, 3)); !adopted) {
        std::fprintf(stderr, "%s\n", adopted.error().message.c_str());
        return 1;
    }
    std::thread io_thread([&] { io.run(); });
    const auto on_io = [&](auto f) {
        std::packaged_task<decltype(f())()> task(std::move(f));
        auto result = task.get_future();
        asio::post(io, [&task] { task(); });
        return result.get();
    };

    // Published from r2dctl's start until it exits (it connects at some point: publish all along).
    std::atomic<bool> done{false};
    std::thread publisher([&] {
        const auto start = Clock::now();
        for (std::uint64_t seq = 1; !done; ++seq) {
            std::this_thread::sleep_until(start + std::chrono::microseconds(25'000 * seq));
            auto frame = scan_frame(seq);
            on_io([&] { server->publish_cloud(frame); });
        }
    });

    const std::string secs = std::to_string(seconds);
    std::vector<std::string> args = {r2dctl, "--socket", socket_path, "record", "--seconds", secs, "-o", output};
    if (ascii) args.emplace_back("--ascii");
    const auto started = Clock::now();
    const pid_t pid = ::fork();
    if (pid == 0) {
        std::vector<char*> argv_c;
        for (auto& a : args) argv_c.push_back(a.data());
        argv_c.push_back(nullptr);
        ::execv(argv_c[0], argv_c.data());
        ::_exit(127);
    }
    int status = 0;
    rusage usage{};
    ::wait4(pid, &status, 0, &usage);
    const double wall = std::chrono::duration<double>(Clock::now() - started).count();
    done = true;
    publisher.join();
    const auto stats = on_io([&] { return server->stats(); });
    on_io([&] {
        server->stop();
        server.reset();
        return 0;
    });
    guard.reset();
    io_thread.join();

    std::error_code ec;
    const auto file_bytes = std::filesystem::file_size(output, ec);
    std::printf("r2dctl: %s\n", r2dctl.c_str());
    std::printf("record --seconds %.0f %s%s: exit %d, %.1f s wall, peak RSS %.1f MiB, user %.2f s, sys %.2f s\n", seconds, format.c_str(),
                ascii ? " ascii" : " binary", WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status), wall,
                static_cast<double>(usage.ru_maxrss) / 1024.0, static_cast<double>(usage.ru_utime.tv_sec) + usage.ru_utime.tv_usec * 1e-6,
                static_cast<double>(usage.ru_stime.tv_sec) + usage.ru_stime.tv_usec * 1e-6);
    std::printf("  frames published %llu, dropped %llu; file %.1f MB (%llu bytes)\n", static_cast<unsigned long long>(stats.frames_published),
                static_cast<unsigned long long>(stats.frames_dropped), static_cast<double>(ec ? 0 : file_bytes) / 1e6,
                static_cast<unsigned long long>(ec ? 0 : file_bytes));
    std::filesystem::remove_all(dir, ec);
    return 0;
}
