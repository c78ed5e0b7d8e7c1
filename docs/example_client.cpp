// A minimal r2dlidard client (docs/protocol.md), built with the benchmarks so that it keeps
// compiling: connects, checks the protocol version, subscribes to scan clouds with x, y, z only,
// and prints each cloud's size and centroid.
//
//   example_client [socket-path] [clouds]     (defaults: /run/r2dlidard.sock, 10)
//
// Link with r2d_client (target_link_libraries(your_target PRIVATE r2d_client)).
#include "r2d/client/connection.hpp"

#include <cstdio>
#include <cstdlib>
#include <string>

int main(int argc, char** argv) {
    namespace rc = r2d::client;
    const std::string path = argc > 1 ? argv[1] : std::string(rc::default_socket_path);
    const int clouds = argc > 2 ? std::atoi(argv[2]) : 10;
    try {
        rc::Connection daemon = rc::Connection::connect_unix(path);
        if (daemon.version().value("proto_major", 0) != rc::proto_major) {
            std::fprintf(stderr, "protocol %d.x spoken, this client knows %d.x\n", daemon.version().value("proto_major", 0), rc::proto_major);
            return 2;
        }

        rc::WatchRequest watch;
        watch.scans = true;
        watch.fields = rc::FieldSet();
        for (rc::Field f : {rc::Field::x, rc::Field::y, rc::Field::z}) watch.fields.insert(f);
        const rc::Message answer = daemon.request(watch);
        if (answer.cls == "ERROR") {
            std::fprintf(stderr, "WATCH refused: %s\n", answer.json.value("message", std::string()).c_str());
            return 1;
        }

        for (int received = 0; received < clouds;) {
            const rc::Message m = daemon.read(std::chrono::seconds(10));
            if (m.cls == "DROPPED") {
                std::printf("(%llu frames dropped: this client reads too slowly)\n", m.json["frames"].get<unsigned long long>());
                continue;
            }
            if (!m.cloud) continue;  // other pushed objects
            double sx = 0;
            double sy = 0;
            double sz = 0;
            const auto points = m.cloud->points();
            for (const rc::Point& p : points) {
                sx += p.x_m;
                sy += p.y_m;
                sz += p.z_m;
            }
            const double n = points.empty() ? 1.0 : static_cast<double>(points.size());
            std::printf("scan %llu: %zu points, centroid (%.3f, %.3f, %.3f) m\n",
                        static_cast<unsigned long long>(m.cloud->header.first_scan), points.size(), sx / n, sy / n, sz / n);
            ++received;
        }
        return 0;
    } catch (const rc::ClientError& e) {
        std::fprintf(stderr, "example_client: %s\n", e.what());
        return 1;
    }
}
