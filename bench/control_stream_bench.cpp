// Throughput of the control server's cloud stream: scan frames of 1081 points (all fields, 28
// bytes a point, 30 KB a frame: a UTM-30LX scan at 40 Hz is 1.2 MB/s) delivered to 1, 8 and 32
// clients over the unix socket, each reading with the client library (r2d_client) on its own
// thread. Two regimes:
//   lossless: the publisher never runs more than half a queue ahead of the slowest client, so
//             nothing is dropped: the rate every client gets every frame at;
//   flood:    frames published as fast as the publisher can hand them to the io thread, one
//             per hop, the queues dropping what clients cannot take: what the server delivers,
//             and how much it drops, under overload.
// Then the same for half-sweep frames (--sweep-points, 400k points: 11 MB at 20 deg/s), which
// clients WATCH as sweeps. For both it prints how long publish_cloud held the io thread (the
// event loop every client and the capture share): p50 and max per call.
// Figures only; nothing passes or fails.
//
//   control_stream_bench [--seconds S] [--clients 1,8,32] [--points 1081] [--sweep-points 400000]
#include "quiet_backend.hpp"
#include "r2d/client/connection.hpp"
#include "r2d/daemon/cloud.hpp"
#include "r2d/daemon/control_server.hpp"
#include "r2d/daemon/notify.hpp"

#include <boost/asio/executor_work_guard.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/post.hpp>

#include "r2d/common/cli.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <future>
#include <memory>
#include <sstream>
#include <thread>
#include <vector>

namespace {

namespace asio = boost::asio;
using Clock = std::chrono::steady_clock;

using r2d::bench::QuietBackend;

std::vector<r2d::daemon::CloudFramePtr> make_frames(std::size_t count, std::size_t points, r2d::daemon::CloudKind kind) {
    std::vector<r2d::daemon::CloudFramePtr> frames;
    for (std::size_t k = 0; k < count; ++k) {
        auto f = std::make_shared<r2d::daemon::CloudFrame>();
        f->kind = kind;
        f->first_scan = f->last_scan = k;
        f->stamp_ns = static_cast<std::int64_t>(k) * 25'000'000;
        f->points.resize(points);
        for (std::size_t i = 0; i < points; ++i) {
            auto& p = f->points[i];
            p.x_m = static_cast<float>(i) * 0.01F;
            p.y_m = static_cast<float>(k);
            p.z_m = 1.0F;
            p.intensity = 1000.0F;
            p.t_s = static_cast<float>(i) * 25e-6F;
            p.scan = static_cast<std::uint32_t>(k);
            p.beam = static_cast<std::uint16_t>(i);
        }
        frames.push_back(f);
    }
    return frames;
}

struct Result {
    double publish_seconds = 0;
    double seconds = 0;  ///< publishing and draining
    std::uint64_t published = 0;
    std::uint64_t delivered = 0;  ///< summed over clients
    std::uint64_t bytes = 0;      ///< payload + header bytes received, summed over clients
    std::uint64_t dropped = 0;
    std::vector<double> publish_ms;  ///< per publish_cloud call, on the io thread
};

double percentile(std::vector<double> v, double q) {
    if (v.empty()) return 0.0;
    std::sort(v.begin(), v.end());
    return v[std::min(v.size() - 1, static_cast<std::size_t>(q * static_cast<double>(v.size())))];
}

Result run(std::size_t clients, bool lossless, double seconds, std::size_t points, r2d::daemon::CloudKind kind) {
    const auto dir = std::filesystem::temp_directory_path() / ("r2d-bench-" + std::to_string(::getpid()));
    std::filesystem::create_directories(dir);
    const std::string path = (dir / "s.sock").string();
    asio::io_context io;
    auto guard = asio::make_work_guard(io);
    QuietBackend backend;
    r2d::daemon::ControlServerOptions options;
    options.max_queued_frames = 8;
    auto server = std::make_unique<r2d::daemon::ControlServer>(io, backend, options);
    std::vector<r2d::daemon::ListenFd> none;
    auto opened = r2d::daemon::open_unix_listener(none, "control", path, 0600);
    if (!opened) throw std::runtime_error(opened.error().message);
    auto listener = std::move(*opened);
    if (auto adopted = server->listen_unix_fd(::fcntl(listener.fd(), F_DUPFD_CLOEXEC, 3)); !adopted)
        throw std::runtime_error(adopted.error().message);
    std::thread io_thread([&] { io.run(); });

    // Few distinct sweep frames: each is 11 MB.
    const bool sweeps = kind == r2d::daemon::CloudKind::half_sweep;
    const auto frames = make_frames(sweeps ? 4 : 64, points, kind);
    std::vector<std::atomic<std::uint64_t>> received(clients);
    std::vector<std::atomic<std::uint64_t>> received_bytes(clients);
    std::atomic<bool> stop{false};
    std::vector<std::thread> readers;
    std::atomic<std::size_t> ready{0};
    for (std::size_t c = 0; c < clients; ++c) {
        readers.emplace_back([&, c] {
            auto conn = r2d::client::Connection::connect_unix(path);
            r2d::client::WatchRequest w;
            w.scans = !sweeps;
            w.sweeps = sweeps;
            conn.request(w);
            ++ready;
            while (!stop) {
                try {
                    auto m = conn.read(std::chrono::milliseconds(200));
                    if (m.cloud) {
                        received_bytes[c] += m.cloud->payload.size() + m.json.dump().size() + 1;
                        ++received[c];
                    }
                } catch (const r2d::client::ClientError& e) {
                    if (e.kind() != r2d::client::ClientError::Kind::timeout) {
                        std::fprintf(stderr, "client %zu: %s\n", c, e.what());
                        break;
                    }
                }
            }
        });
    }
    while (ready < clients) std::this_thread::sleep_for(std::chrono::milliseconds(1));

    const auto on_io = [&](auto f) {
        std::packaged_task<decltype(f())()> task(std::move(f));
        auto result = task.get_future();
        asio::post(io, [&task] { task(); });
        return result.get();
    };
    const auto start = Clock::now();
    const auto end = start + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(seconds));
    std::uint64_t published = 0;
    std::vector<double> publish_ms;
    const auto publish = [&] {
        on_io([&] {
            const auto t0 = Clock::now();
            server->publish_cloud(frames[published % frames.size()]);
            publish_ms.push_back(std::chrono::duration<double, std::milli>(Clock::now() - t0).count());
        });
    };
    while (Clock::now() < end) {
        if (lossless) {
            // Half a queue ahead of the slowest client at most.
            std::uint64_t slowest = published;
            for (auto& r : received) slowest = std::min<std::uint64_t>(slowest, r);
            if (published - slowest >= options.max_queued_frames / 2) {
                std::this_thread::yield();
                continue;
            }
            publish();
            ++published;
        } else {
            // One frame per hop to the io thread, as the capture pipeline does: the writes run
            // between the publications.
            publish();
            ++published;
        }
    }
    // Let the queues drain (in flood mode what is queued is still delivered).
    const double publish_seconds = std::chrono::duration<double>(Clock::now() - start).count();
    const auto drain_end = Clock::now() + std::chrono::seconds(sweeps ? 10 : 2);
    for (;;) {
        std::uint64_t total = 0;
        for (auto& r : received) total += r;
        if (total + on_io([&] { return server->stats().frames_dropped; }) >= published * clients || Clock::now() > drain_end) break;
        std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    const double elapsed = std::chrono::duration<double>(Clock::now() - start).count();
    Result r;
    r.publish_seconds = publish_seconds;
    r.seconds = elapsed;
    r.published = published;
    r.publish_ms = std::move(publish_ms);
    for (std::size_t c = 0; c < clients; ++c) {
        r.delivered += received[c];
        r.bytes += received_bytes[c];
    }
    r.dropped = on_io([&] { return server->stats().frames_dropped; });
    stop = true;
    for (auto& t : readers) t.join();
    on_io([&] {
        server->stop();
        server.reset();
    });
    guard.reset();
    io_thread.join();
    std::filesystem::remove_all(dir);
    return r;
}

}  // namespace

int main(int argc, char** argv) {
    r2d::cli::App app("control stream throughput: scan frames, then half-sweep frames, to 1, 8 and 32 clients");
    double seconds = 3.0;
    std::vector<std::size_t> client_counts = {1, 8, 32};
    std::size_t points = 1081;
    std::size_t sweep_points = 400'000;
    std::vector<std::string> kinds = {"scans", "sweeps"};
    app.add_option("--seconds", seconds, "publishing time per run")->check(r2d::cli::positive());
    app.add_option("--clients", client_counts, "client counts")->delimiter(',');
    app.add_option("--points", points, "points per scan frame")->check(r2d::cli::positive());
    app.add_option("--sweep-points", sweep_points, "points per half-sweep frame")->check(r2d::cli::positive());
    app.add_option("--kinds", kinds, "frame kinds to run: scans, sweeps")->delimiter(',')->check(r2d::cli::one_of({"scans", "sweeps"}));
    if (const auto exit_code = app.parse(argc, argv)) return *exit_code;

    for (const std::string& kind_name : kinds) {
        const bool sweeps = kind_name == "sweeps";
        const std::size_t n_points = sweeps ? sweep_points : points;
        const double frame_bytes = static_cast<double>(n_points) * 28.0;
        std::printf("%s frames of %zu points (%.1f KB payload), queue 8 frames per client, %.1f s per run\n", sweeps ? "half-sweep" : "scan",
                    n_points, frame_bytes / 1024.0, seconds);
        std::printf("%-9s %7s %12s %14s %14s %12s %10s %22s\n", "regime", "clients", "published/s", "delivered/s", "per client/s",
                    "MB/s total", "dropped", "publish p50/max ms");
        for (const bool lossless : {true, false}) {
            for (std::size_t n : client_counts) {
                const Result r = run(n, lossless, seconds, n_points, sweeps ? r2d::daemon::CloudKind::half_sweep : r2d::daemon::CloudKind::scan);
                const double max_ms = r.publish_ms.empty() ? 0.0 : *std::max_element(r.publish_ms.begin(), r.publish_ms.end());
                std::printf("%-9s %7zu %12.1f %14.1f %14.1f %12.1f %10llu %12.3f/%.3f\n", lossless ? "lossless" : "flood", n,
                            static_cast<double>(r.published) / r.publish_seconds, static_cast<double>(r.delivered) / r.seconds,
                            static_cast<double>(r.delivered) / r.seconds / static_cast<double>(n),
                            static_cast<double>(r.bytes) / r.seconds / 1e6, static_cast<unsigned long long>(r.dropped),
                            percentile(r.publish_ms, 0.5), max_ms);
                std::fflush(stdout);
            }
        }
    }
    std::printf("(a UTM-30LX at 40 Hz needs 40 scan frames/s per client; at 20 deg/s a half sweep comes every 9 s)\n");
    return 0;
}
