#include "r2d/calib/sweep_file.hpp"
#include "r2d/daemon/atomic_file.hpp"
#include "r2d/daemon/capture.hpp"

#include <algorithm>
#include <charconv>
#include <cstdio>
#include <ctime>
#include <exception>
#include <sstream>
#include <system_error>

namespace r2d::daemon {

namespace {

constexpr std::string_view kPrefix = "sweep-";
constexpr std::string_view kSuffix = ".r2dsweep";

std::string real_text(double v) {
    char buf[64];
    const auto r = std::to_chars(buf, buf + sizeof buf, v);
    return std::string(buf, r.ptr);
}

struct UtcParts {
    std::tm tm{};
    int millis = 0;
};

UtcParts utc(std::int64_t unix_ns) {
    std::int64_t seconds = unix_ns / 1'000'000'000;
    std::int64_t rest = unix_ns % 1'000'000'000;
    if (rest < 0) {
        rest += 1'000'000'000;
        --seconds;
    }
    UtcParts p;
    const auto t = static_cast<std::time_t>(seconds);
    gmtime_r(&t, &p.tm);
    p.millis = static_cast<int>(rest / 1'000'000);
    return p;
}

bool is_sweep_file_name(const std::string& name) {
    return name.size() > kPrefix.size() + kSuffix.size() && name.starts_with(kPrefix) && name.ends_with(kSuffix);
}

}  // namespace

SweepRecorder::SweepRecorder(RecorderOptions options) : options_(std::move(options)) {
    if (options_.keep_files == 0) options_.keep_files = 1;
}

std::string SweepRecorder::file_name(std::int64_t unix_ns, std::uint64_t sweep_id) {
    const UtcParts p = utc(unix_ns);
    char buf[96];
    // Fixed width, UTC, most significant first: names sort by time (and by id within a
    // millisecond), which is how the oldest files are found.
    std::snprintf(buf, sizeof buf, "sweep-%04d%02d%02dT%02d%02d%02d.%03dZ-%08llu.r2dsweep", p.tm.tm_year + 1900,
                  p.tm.tm_mon + 1, p.tm.tm_mday, p.tm.tm_hour, p.tm.tm_min, p.tm.tm_sec, p.millis,
                  static_cast<unsigned long long>(sweep_id));
    return buf;
}

std::vector<std::filesystem::path> SweepRecorder::files(std::string* error) const {
    std::vector<std::filesystem::path> out;
    std::error_code ec;
    std::filesystem::directory_iterator it(options_.directory, ec);
    if (ec) {
        if (error) *error = options_.directory.string() + ": " + ec.message();
        return out;
    }
    for (const std::filesystem::directory_iterator end; it != end; it.increment(ec)) {
        if (ec) break;
        const std::string name = it->path().filename().string();
        std::error_code type_ec;
        if (is_sweep_file_name(name) && it->is_regular_file(type_ec)) out.push_back(it->path());
    }
    if (ec && error) *error = options_.directory.string() + ": " + ec.message();
    std::sort(out.begin(), out.end(),
              [](const auto& a, const auto& b) { return a.filename().string() < b.filename().string(); });
    return out;
}

RecordResult SweepRecorder::record(const calib::Sweep& sweep, const SweepInfo& info, std::int64_t unix_ns) {
    RecordResult result;
    const std::filesystem::path path = options_.directory / file_name(unix_ns, info.id);
    std::string bytes;
    try {
        calib::SweepFileMeta meta;
        meta.source = options_.source;
        meta.device = options_.device;
        const UtcParts p = utc(unix_ns);
        char created[96];
        std::snprintf(created, sizeof created, "%04d-%02d-%02dT%02d:%02d:%02d.%03dZ", p.tm.tm_year + 1900,
                      p.tm.tm_mon + 1, p.tm.tm_mday, p.tm.tm_hour, p.tm.tm_min, p.tm.tm_sec, p.millis);
        meta.created_utc = created;
        meta.notes = {{"sweep_id", std::to_string(info.id)},
                      {"first_seq", std::to_string(info.first_seq)},
                      {"last_seq", std::to_string(info.last_seq)},
                      {"missed_scans", std::to_string(info.missed_scans)},
                      {"pan_direction", std::to_string(info.pan_direction)},
                      {"pan_travel_rad", real_text(info.pan_travel_rad)},
                      {"tilt_rad", info.tilts_rad.empty() ? std::string("") : real_text(info.tilts_rad.front())},
                      {"calibration_version", std::to_string(info.calibration_version_last)}};
        std::ostringstream out(std::ios::binary);
        calib::write_sweep(out, sweep, meta);
        bytes = std::move(out).str();
    } catch (const std::exception& e) {
        result.error = path.string() + ": cannot encode the sweep: " + e.what();
        return result;
    }
    if (auto e = write_file_atomically(path, bytes, 0644)) {
        result.error = e->message;
        return result;
    }
    result.path = path;

    std::string list_error;
    std::vector<std::filesystem::path> existing = files(&list_error);
    if (!list_error.empty()) result.warnings.push_back("cannot list old sweep files: " + list_error);
    if (existing.size() > options_.keep_files) {
        const std::size_t excess = existing.size() - options_.keep_files;
        for (std::size_t i = 0; i < excess; ++i) {
            if (existing[i] == path) continue;  // a clock step back: never delete what was just written
            std::error_code ec;
            std::filesystem::remove(existing[i], ec);
            if (ec) result.warnings.push_back(existing[i].string() + ": cannot delete: " + ec.message());
        }
    }
    return result;
}

}  // namespace r2d::daemon
