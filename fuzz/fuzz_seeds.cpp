// Writes the binary and JSON seeds of the fuzz targets with the project's own writers (so that
// they follow the formats as these change): fuzz_seeds DIR writes DIR/<target>/<seed>. The text
// seeds of the SCIP, PTU and request targets are in corpus/; the TOML seeds are the shipped
// configurations (scripts/fuzz.sh copies them).
#include "r2d/calib/json.hpp"
#include "r2d/calib/sweep_file.hpp"
#include "r2d/client/protocol.hpp"
#include "r2d/client/requests.hpp"
#include "r2d/daemon/state_store.hpp"
#include "r2d/transport/bytelog.hpp"

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <limits>
#include <sstream>
#include <string>

namespace {

namespace fs = std::filesystem;
using namespace r2d;

fs::path g_dir;

/// `control` is the fuzz input's leading control byte (fuzz_util.hpp); -1: none.
void put(const std::string& target, const std::string& name, const std::string& bytes, int control = 0) {
    fs::create_directories(g_dir / target);
    std::ofstream out(g_dir / target / name, std::ios::binary | std::ios::trunc);
    if (control >= 0) out.put(static_cast<char>(control));
    out << bytes;
}

calib::RigInstallation installation() {
    calib::RigInstallation r;
    r.alpha_rad = 0.06544984694978735;
    r.gamma_rad = -0.0017;
    r.t_m = {0.004, -0.003, 0.05};
    r.range_offset_m = 0.008;
    r.latency_s = 0.0012;
    r.tilt_lever_arm_m = {0.0, 0.001, 0.05};
    r.tilt_axis = {0.0, -1.0, 0.0};
    return r;
}

void sweep_seeds() {
    calib::PpValues pp;
    pp.amin = 539;
    pp.amax = 541;
    calib::Sweep s;
    s.geometry = calib::ScanGeometry::from_pp(pp).value().with_scan_period_s(0.02505);
    s.epoch_ns = 1'234'567'890'123LL;
    s.resize(3);
    for (Eigen::Index scan = 0; scan < 3; ++scan) {
        s.scans[static_cast<std::size_t>(scan)] = {100 + static_cast<std::uint64_t>(scan), 0.1 + 0.025 * static_cast<double>(scan)};
        for (std::int32_t step = pp.amin; step <= pp.amax; ++step) {
            const Eigen::Index k = s.index(scan, step);
            s.range_m[k] = 1.0 + 0.1 * static_cast<double>(k);
            s.intensity[k] = static_cast<std::uint16_t>(1000 + 37 * k);
            s.time_s[k] = s.scans[static_cast<std::size_t>(scan)].stamp_s + step * 1.7361e-5;
            s.pan_rad[k] = 0.01 * static_cast<double>(k);
            s.pan_sigma_rad[k] = 1e-5;
            s.tilt_rad[k] = -0.01;
        }
    }
    s.range_m[4] = std::numeric_limits<double>::quiet_NaN();
    calib::SweepFileMeta meta;
    meta.source = "r2dsim 0.1.0";
    meta.created_utc = "2026-12-16T11:00:00Z";
    meta.device = "H1234567";
    std::ostringstream plain;
    calib::write_sweep(plain, s, meta);
    put("fuzz_sweep_file", "plain", plain.str());
    put("fuzz_sweep_file", "plain_crc", plain.str(), 0x80);
    meta.truth = installation();
    meta.notes = {{"sweep_id", "7"}, {"room", "analysis room"}};
    std::ostringstream truth;
    calib::write_sweep(truth, s, meta);
    put("fuzz_sweep_file", "truth_crc", truth.str(), 0x80);
}

void state_seeds() {
    daemon::CalibrationState s;
    s.installation = installation();
    s.covariance_params = {calib::Param::alpha, calib::Param::tx};
    s.covariance.resize(2, 2);
    s.covariance << 1e-8, 2e-9, 2e-9, 4e-8;
    s.unix_ns = 1'797'424'495'123'456'789;
    s.pipeline = "paper";
    s.quality = {{"ceiling_rms_mm", 1.25}, {"planes", {{{"n", 3}}, {{"n", 4}}}}, {"has_ceiling", true}};
    daemon::AlphaRecord a;
    a.unix_ns = s.unix_ns + 1'000'000'000;
    a.alpha_rad = 0.0655;
    a.sigma_rad = 3e-5;
    a.accepted = true;
    a.reason = "accepted";
    s.alpha_history.push_back(a);
    a.alpha_rad = std::numeric_limits<double>::quiet_NaN();
    a.accepted = false;
    a.reason = "no ceiling";
    s.alpha_history.push_back(a);
    daemon::OnlineAlphaState online;  // the filter, with a change
    online.unix_ns = s.unix_ns + 1'500'000'000;
    online.alpha_rad = 0.0656;
    online.sigma_rad = 8e-6;
    online.rate_rad_per_s = 4.8e-8;
    online.sweeps_fused = 12;
    online.last_change_kind = "confirmed";
    online.last_change_sweep = 40;
    online.last_change_unix_ns = s.unix_ns + 1'200'000'000;
    online.last_change_from_rad = 0.0650;
    online.last_change_to_rad = 0.0656;
    s.online_alpha = online;
    const auto j = daemon::state_to_json(s, s.unix_ns + 2'000'000'000).value();
    put("fuzz_state_file", "state", j.dump(2) + "\n");
    put("fuzz_state_file", "fresh", daemon::state_to_json(daemon::CalibrationState{}, 1).value().dump() + "\n");
    put("fuzz_installation_json", "initial", nlohmann::json{{"installation", calib::installation_json(s.installation)}}.dump(2));
    put("fuzz_installation_json", "partial", R"({"installation": {"alpha_rad": 0.1, "t_m": [0, 0, 0.05]}})");
}

void bytelog_seed() {
    const fs::path path = g_dir / "fuzz_bytelog" / "session";
    fs::create_directories(path.parent_path());
    transport::ByteLogWriter w;
    w.open(path.string(), "r2d byte log; source tcp 127.0.0.1:10940; clock CLOCK_MONOTONIC");
    w.append(100, transport::RecordKind::open, "tcp 127.0.0.1:10940");
    w.append(200, transport::RecordKind::tx, "VV\n");
    w.append(300, transport::RecordKind::rx, "VV\n00P\nPROT:SCIP 2.0;N\n\n");
    w.append(400, transport::RecordKind::close, "closed by host");
    w.close();
}

void cloud_seeds() {
    std::string stream = R"({"class":"VERSION","proto":[1,1],"daemon":"r2dlidard 0.1.0"})" "\n";
    stream += R"({"class":"STATUS","mode":"capture","id":3})" "\n";
    for (const auto fields : {client::FieldSet::all(), client::FieldSet::from_bits(0x47)}) {
        client::CloudHeader h;
        h.kind = client::CloudKind::sweep;
        h.sweep_id = 4;
        h.half = client::SweepHalf::followed;
        h.complete = false;
        h.incomplete_reason = "ptu stalled";
        h.stamp_ns = 123456789;
        h.stamp_unix_ns = 1'797'424'495'123'456'789;
        h.received_ns = 123456999;
        h.first_scan = 10;
        h.last_scan = 11;
        h.calibration_version = 2;
        h.layout = client::PointLayout::for_fields(fields);
        std::vector<client::Point> points(2);
        points[0] = {1.0F, 2.0F, 3.0F, 400.0F, 0.001F, 10, 540};
        points[1] = {-1.5F, 0.25F, 2.0F, 90.0F, 0.002F, 11, 541};
        h.count = points.size();
        h.bytes = h.count * h.layout.point_step;
        std::vector<std::byte> payload(h.bytes);
        client::encode_points<client::Point>(h.layout, points, payload.data());
        stream += client::dump_line(h.to_json()) + "\n";
        stream.append(reinterpret_cast<const char*>(payload.data()), payload.size());
    }
    stream += R"({"class":"ERROR","field":"mode","reason":"not one of idle, capture, calibrate"})" "\n";
    put("fuzz_cloud_decoder", "stream", stream, 0x30);
    put("fuzz_cloud_decoder", "stream_small_limit", stream, 0x10);
}

}  // namespace

int main(int argc, char** argv) {
    if (argc != 2) {
        std::fprintf(stderr, "usage: fuzz_seeds DIR\n");
        return 2;
    }
    g_dir = argv[1];
    sweep_seeds();
    state_seeds();
    bytelog_seed();
    cloud_seeds();
    return 0;
}
