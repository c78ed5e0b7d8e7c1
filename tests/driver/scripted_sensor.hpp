// Builds byte logs that script a UTM-30LX conversation, for driving the real driver through the
// real ReplayTransport in unit tests. Replies are framed with the codec's sensor-side encoder.
#pragma once

#include "r2d/scip/encoding.hpp"
#include "r2d/scip/reply_encoder.hpp"
#include "r2d/transport/bytelog.hpp"

#include <atomic>
#include <cstdint>
#include <filesystem>
#include <stdexcept>
#include <string>
#include <vector>
#include <unistd.h>

namespace r2d::test {

/// A unique path under the temp directory, removed when the object dies.
class TempPath {
public:
    explicit TempPath(const std::string& stem) {
        static std::atomic<int> counter{0};
        path_ = (std::filesystem::temp_directory_path() /
                 (stem + "-" + std::to_string(::getpid()) + "-" + std::to_string(counter++)))
                    .string();
    }
    ~TempPath() {
        std::error_code ec;
        std::filesystem::remove(path_, ec);
    }
    TempPath(const TempPath&) = delete;
    TempPath& operator=(const TempPath&) = delete;
    [[nodiscard]] const std::string& str() const noexcept { return path_; }

private:
    std::string path_;
};

inline std::string status_block(std::string_view echo, char s0, char s1) {
    std::string out(echo);
    out += '\n';
    scip::append_status_line(out, scip::Status::of(s0, s1));
    out += '\n';
    return out;
}

inline std::string info_block(std::string_view echo, const std::vector<std::pair<std::string, std::string>>& kv) {
    std::string out(echo);
    out += '\n';
    scip::append_status_line(out, scip::Status::of('0', '0'));
    for (const auto& [k, v] : kv) scip::append_info_line(out, k, v);
    out += '\n';
    return out;
}

inline std::string vv_reply() {
    return info_block("VV", {{"VEND", "Hokuyo Automatic Co.,Ltd."},
                             {"PROD", "SOKUIKI Sensor TOP-URG UTM-30LX"},
                             {"FIRM", "P.1.05(17/Apr./2009)"},
                             {"PROT", "SCIP 2.0"},
                             {"SERI", "00903971"}});
}

inline std::string pp_reply(int amax = 1080, int afrt = 540) {
    return info_block("PP", {{"MODL", "UTM-30LX(Hokuyo Automatic Co.,Ltd.)"},
                             {"DMIN", "23"},
                             {"DMAX", "60000"},
                             {"ARES", "1440"},
                             {"AMIN", "0"},
                             {"AMAX", std::to_string(amax)},
                             {"AFRT", std::to_string(afrt)},
                             {"SCAN", "2400"}});
}

inline std::string ii_reply(const std::string& stat = "Sensor works well.", bool truncated_scsp_sum = false) {
    std::string out = "II\n";
    scip::append_status_line(out, scip::Status::of('0', '0'));
    scip::append_info_line(out, "MODL", "UTM-30LX(Hokuyo Automatic Co.,Ltd.)");
    scip::append_info_line(out, "LASR", "OFF");
    if (truncated_scsp_sum) {
        // Some firmware sums the SCSP text only up to "<-" (reference §2.4).
        out += "SCSP:Initial(2400[rpm])<-Default setting by user;";
        out += scip::checksum("SCSP:Initial(2400[rpm])");
        out += '\n';
    } else {
        scip::append_info_line(out, "SCSP", "Initial(2400[rpm])<-Default setting by user");
    }
    scip::append_info_line(out, "MESM", "CLASSIC");
    scip::append_info_line(out, "SBPS", "USB Full Speed");
    scip::append_info_line(out, "TIME", "4991D0");
    scip::append_info_line(out, "STAT", stat);
    out += '\n';
    return out;
}

inline std::string tm1_reply(std::uint32_t sensor_ms) {
    std::string out = "TM1\n";
    scip::append_status_line(out, scip::Status::of('0', '0'));
    scip::append_timestamp_line(out, sensor_ms);
    out += '\n';
    return out;
}

/// Ranges of scan `k` of a scripted run: distinct per scan and step, all valid (>= 23 mm).
inline std::vector<std::uint32_t> scripted_ranges(std::uint32_t k, std::size_t n) {
    std::vector<std::uint32_t> r(n);
    for (std::size_t i = 0; i < n; ++i) r[i] = 100 + static_cast<std::uint32_t>((k * 37 + i * 11) % 20000);
    return r;
}
inline std::vector<std::uint32_t> scripted_intensities(std::uint32_t k, std::size_t n) {
    std::vector<std::uint32_t> r(n);
    for (std::size_t i = 0; i < n; ++i) r[i] = 1000 + static_cast<std::uint32_t>((k * 13 + i * 7) % 9000);
    return r;
}

/// "ME0000108001000" data block for stamp `sensor_ms`.
inline std::string me_block(std::string_view request_echo, std::uint32_t sensor_ms,
                            const std::vector<std::uint32_t>& ranges,
                            const std::vector<std::uint32_t>& intensities, bool corrupt = false) {
    std::string out = scip::data_block_echo(request_echo, 0);
    out += '\n';
    scip::append_status_line(out, scip::Status::of('9', '9'));
    scip::append_timestamp_line(out, sensor_ms);
    const std::size_t data_begin = out.size();
    scip::append_data_lines(out, ranges, intensities, 3);
    if (corrupt) {
        // Flip the checksum character of the first data line.
        const std::size_t lf = out.find('\n', data_begin);
        out[lf - 1] = out[lf - 1] == '0' ? '1' : '0';
    }
    out += '\n';
    return out;
}

/// Writes a scripted conversation. Host times advance by explicit amounts so that the replayed
/// clock model is exactly predictable.
class Script {
public:
    explicit Script(const std::string& path) {
        if (auto opened = w_.open(path, "scripted test sensor"); !opened) throw std::runtime_error(opened.error().message);
    }
    std::int64_t t_ns = 1'000'000'000'000;  ///< host clock of the script

    void open() { w_.append(t_ns, transport::RecordKind::open, "scripted"); }
    void close(const std::string& why = "Input/output error") { w_.append(t_ns, transport::RecordKind::close, why); }
    void tx(const std::string& bytes, std::int64_t after_ns = 100'000) {
        t_ns += after_ns;
        w_.append(t_ns, transport::RecordKind::tx, bytes);
    }
    void rx(const std::string& bytes, std::int64_t after_ns = 500'000) {
        t_ns += after_ns;
        w_.append(t_ns, transport::RecordKind::rx, bytes);
    }
    void finish() { w_.close(); }

    /// The driver's handshake with `round_trips` TM1s; TM1 reply i reads sensor_at(host midpoint).
    /// Each round trip: tx at t, rx at t + 1 ms; the sensor value is floor((mid + offset) / 1 ms).
    /// Returns the request line the driver will send for streaming (default options).
    std::string handshake(int round_trips, std::int64_t offset_ns, const std::string& qt_prefix = {},
                          const std::string& ii = ii_reply(), const std::string& req = "ME0000108001000") {
        tx("\nQT\n");
        rx(qt_prefix + "QT\n00P\n\n");
        tx("VV\n");
        rx(vv_reply());
        tx("PP\n");
        rx(pp_reply());
        tx("II\n");
        rx(ii);
        tx("TM0\n");
        rx("TM0\n00P\n\n");
        for (int i = 0; i < round_trips; ++i) {
            tx("TM1\n", 200'000);
            const std::int64_t mid = t_ns + 500'000;
            rx(tm1_reply(sensor_ms_at(mid, offset_ns)), 1'000'000);
        }
        tx("TM2\n");
        rx("TM2\n00P\n\n");
        tx(req + "\n");
        rx(req + "\n00P\n\n");
        return req;
    }

    static std::uint32_t sensor_ms_at(std::int64_t host_ns, std::int64_t offset_ns) {
        const std::int64_t sensor_ns = host_ns + offset_ns;
        return static_cast<std::uint32_t>((sensor_ns / 1'000'000) % scip::kTimestampModulus);
    }

private:
    transport::ByteLogWriter w_;
};

}  // namespace r2d::test
