#include "r2d/daemon/state_store.hpp"

#include "r2d/calib/json.hpp"
#include "r2d/common/json_text.hpp"
#include "r2d/common/log.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <array>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <initializer_list>
#include <limits>
#include <set>
#include <system_error>
#include <utility>

namespace r2d::daemon {

using nlohmann::json;

namespace {

/// A state file this large is not one we wrote (1000 history entries take ~200 kB).
constexpr std::size_t kMaxStateBytes = 16u << 20;
/// What this daemon writes is a few levels deep; the bound leaves room for richer quality summaries.
constexpr std::size_t kMaxStateDepth = 64;

const log::Logger& state_log() {
    static const log::Logger l("state");
    return l;
}

// ---- strict reading: any problem throws Bad, which state_from_json turns into its message ----

struct Bad {
    std::string what;
};

[[noreturn]] void bad(std::string what) { throw Bad{std::move(what)}; }

void only_keys(const json& o, const std::string& where, std::initializer_list<std::string_view> allowed) {
    for (const auto& [key, value] : o.items()) {
        bool known = false;
        for (std::string_view a : allowed) known = known || key == a;
        if (!known) bad(where + ": unknown key \"" + key + "\"");
    }
}

const json& member(const json& o, const std::string& where, std::string_view key) {
    const auto it = o.find(key);
    if (it == o.end()) bad(where + ": missing \"" + std::string(key) + "\"");
    return *it;
}

const json& object_member(const json& o, const std::string& where, std::string_view key) {
    const json& v = member(o, where, key);
    if (!v.is_object()) bad(where + "." + std::string(key) + " is not an object");
    return v;
}

std::int64_t int64_member(const json& o, const std::string& where, std::string_view key) {
    const json& v = member(o, where, key);
    if (v.is_number_unsigned()) {
        if (v.get<std::uint64_t>() > static_cast<std::uint64_t>(std::numeric_limits<std::int64_t>::max()))
            bad(where + "." + std::string(key) + " is out of range");
        return static_cast<std::int64_t>(v.get<std::uint64_t>());
    }
    if (!v.is_number_integer()) bad(where + "." + std::string(key) + " is not an integer");
    return v.get<std::int64_t>();
}

std::string string_member(const json& o, const std::string& where, std::string_view key) {
    const json& v = member(o, where, key);
    if (!v.is_string()) bad(where + "." + std::string(key) + " is not a string");
    return v.get<std::string>();
}

bool bool_member(const json& o, const std::string& where, std::string_view key) {
    const json& v = member(o, where, key);
    if (!v.is_boolean()) bad(where + "." + std::string(key) + " is not true or false");
    return v.get<bool>();
}

/// A finite number, or (when `null_is_nan`) null for "no value".
double number_member(const json& o, const std::string& where, std::string_view key, bool null_is_nan = false) {
    const json& v = member(o, where, key);
    if (null_is_nan && v.is_null()) return std::numeric_limits<double>::quiet_NaN();
    if (!v.is_number() || !std::isfinite(v.get<double>()))
        bad(where + "." + std::string(key) + " is not a finite number");
    return v.get<double>();
}

/// An optional informational timestamp: a string when present.
void optional_time(const json& o, const std::string& where) {
    const auto it = o.find("time");
    if (it != o.end() && !it->is_string()) bad(where + ".time is not a string");
}

constexpr std::array<std::string_view, 9> kInstallationKeys{
    "alpha_rad", "gamma_rad", "psi_rad", "t_m", "range_offset_m", "latency_s", "tilt_lever_arm_m",
    "tilt_zero_error_rad", "tilt_axis"};

calib::RigInstallation read_installation(const json& j, const std::string& where) {
    if (!j.is_object()) bad(where + " is not an object");
    // Every key is written on save, so a missing one means the file is not what we wrote.
    for (std::string_view k : kInstallationKeys)
        if (!j.contains(k)) bad(where + ": missing \"" + std::string(k) + "\"");
    auto rig = calib::installation_from_json(j);
    if (!rig) bad(where + ": " + rig.error().message);
    return *rig;
}

void read_covariance(const json& j, const std::string& where, CalibrationState& s) {
    only_keys(j, where, {"params", "matrix"});
    const json& params = member(j, where, "params");
    if (!params.is_array()) bad(where + ".params is not an array");
    std::set<calib::Param> seen;
    for (const json& p : params) {
        if (!p.is_string()) bad(where + ".params holds a non-string");
        const auto param = calib::param_from_name(p.get<std::string>());
        if (!param) bad(where + ".params: unknown parameter \"" + p.get<std::string>() + "\"");
        if (!seen.insert(*param).second) bad(where + ".params: \"" + p.get<std::string>() + "\" twice");
        s.covariance_params.push_back(*param);
    }
    const json& matrix = member(j, where, "matrix");
    const std::size_t n = s.covariance_params.size();
    if (!matrix.is_array() || matrix.size() != n)
        bad(where + ".matrix is not an array of " + std::to_string(n) + " rows (one per parameter)");
    s.covariance.resize(static_cast<Eigen::Index>(n), static_cast<Eigen::Index>(n));
    for (std::size_t r = 0; r < n; ++r) {
        const json& row = matrix[r];
        if (!row.is_array() || row.size() != n)
            bad(where + ".matrix row " + std::to_string(r) + " is not an array of " + std::to_string(n) + " numbers");
        for (std::size_t c = 0; c < n; ++c) {
            const json& x = row[c];
            if (!x.is_number() || !std::isfinite(x.get<double>()))
                bad(where + ".matrix[" + std::to_string(r) + "][" + std::to_string(c) + "] is not a finite number");
            s.covariance(static_cast<Eigen::Index>(r), static_cast<Eigen::Index>(c)) = x.get<double>();
        }
    }
}

AlphaRecord read_alpha(const json& j, const std::string& where) {
    if (!j.is_object()) bad(where + " is not an object");
    only_keys(j, where, {"time", "unix_ns", "sweep", "alpha_rad", "sigma_rad", "accepted", "reason"});
    optional_time(j, where);
    AlphaRecord a;
    a.unix_ns = int64_member(j, where, "unix_ns");
    if (j.contains("sweep")) {
        const std::int64_t id = int64_member(j, where, "sweep");
        if (id < 0) bad(where + ".sweep is negative");
        a.sweep_id = static_cast<std::uint64_t>(id);
    }
    a.alpha_rad = number_member(j, where, "alpha_rad", true);
    a.sigma_rad = number_member(j, where, "sigma_rad", true);
    a.accepted = bool_member(j, where, "accepted");
    a.reason = string_member(j, where, "reason");
    if (a.accepted && !(std::isfinite(a.alpha_rad) && std::isfinite(a.sigma_rad)))
        bad(where + ": accepted without a value");
    return a;
}

OnlineAlphaState read_online_alpha(const json& j) {
    const std::string where = "online_alpha";
    if (!j.is_object()) bad(where + " is not an object");
    only_keys(j, where, {"time", "unix_ns", "alpha_rad", "sigma_rad", "rate_rad_per_s", "sweeps_fused", "last_change"});
    optional_time(j, where);
    OnlineAlphaState o;
    o.unix_ns = int64_member(j, where, "unix_ns");
    o.alpha_rad = number_member(j, where, "alpha_rad", false);
    o.sigma_rad = number_member(j, where, "sigma_rad", false);
    if (!(o.sigma_rad > 0.0)) bad(where + ".sigma_rad is not positive");
    o.rate_rad_per_s = number_member(j, where, "rate_rad_per_s", false);
    const std::int64_t fused = int64_member(j, where, "sweeps_fused");
    if (fused < 0) bad(where + ".sweeps_fused is negative");
    o.sweeps_fused = static_cast<std::uint64_t>(fused);
    if (const auto change = j.find("last_change"); change != j.end()) {
        const std::string at = where + ".last_change";
        if (!change->is_object()) bad(at + " is not an object");
        only_keys(*change, at, {"kind", "sweep", "time", "unix_ns", "from_rad", "to_rad"});
        optional_time(*change, at);
        o.last_change_kind = string_member(*change, at, "kind");
        if (o.last_change_kind != "confirmed" && o.last_change_kind != "cusum" && o.last_change_kind != "calibration")
            bad(at + ".kind is not confirmed, cusum or calibration");
        const std::int64_t sweep = int64_member(*change, at, "sweep");
        if (sweep < 0) bad(at + ".sweep is negative");
        o.last_change_sweep = static_cast<std::uint64_t>(sweep);
        o.last_change_unix_ns = int64_member(*change, at, "unix_ns");
        o.last_change_from_rad = number_member(*change, at, "from_rad", false);
        o.last_change_to_rad = number_member(*change, at, "to_rad", false);
    }
    return o;
}

json number_or_null(double x) { return std::isfinite(x) ? json(x) : json(nullptr); }

Result<json> online_alpha_json(const OnlineAlphaState& o) {
    if (!std::isfinite(o.alpha_rad) || !(o.sigma_rad > 0.0) || !std::isfinite(o.sigma_rad) ||
        !std::isfinite(o.rate_rad_per_s) || !std::isfinite(o.last_change_from_rad) || !std::isfinite(o.last_change_to_rad))
        return r2d::fail("the online α filter's state has a non-finite value or a σ that is not positive");
    json j = {{"time", iso8601_utc(o.unix_ns)},  {"unix_ns", o.unix_ns},
              {"alpha_rad", o.alpha_rad},         {"sigma_rad", o.sigma_rad},
              {"rate_rad_per_s", o.rate_rad_per_s}, {"sweeps_fused", o.sweeps_fused}};
    if (!o.last_change_kind.empty())
        j["last_change"] = {{"kind", o.last_change_kind},
                            {"sweep", o.last_change_sweep},
                            {"time", iso8601_utc(o.last_change_unix_ns)},
                            {"unix_ns", o.last_change_unix_ns},
                            {"from_rad", o.last_change_from_rad},
                            {"to_rad", o.last_change_to_rad}};
    return j;
}

struct ReadOutcome {
    enum { ok, missing, unreadable, corrupt } kind = ok;
    std::string text;  ///< the bytes, or what went wrong
};

ReadOutcome read_state_file(const std::filesystem::path& path) {
    const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
    if (fd < 0) {
        const int err = errno;
        if (err == ENOENT) return {ReadOutcome::missing, {}};
        return {ReadOutcome::unreadable, std::strerror(err)};
    }
    struct Closer {
        int fd;
        ~Closer() { ::close(fd); }
    } closer{fd};
    struct stat st {};
    if (::fstat(fd, &st) != 0) return {ReadOutcome::unreadable, std::strerror(errno)};
    if (S_ISDIR(st.st_mode)) return {ReadOutcome::corrupt, "it is a directory"};
    if (!S_ISREG(st.st_mode)) return {ReadOutcome::corrupt, "it is not a regular file"};
    if (static_cast<std::uint64_t>(st.st_size) > kMaxStateBytes)
        return {ReadOutcome::corrupt, "it is larger than " + std::to_string(kMaxStateBytes >> 20) + " MiB"};
    std::string text;
    std::array<char, 65536> buf{};
    for (;;) {
        const ssize_t n = ::read(fd, buf.data(), buf.size());
        if (n < 0) {
            if (errno == EINTR) continue;
            return {ReadOutcome::unreadable, std::strerror(errno)};
        }
        if (n == 0) break;
        text.append(buf.data(), static_cast<std::size_t>(n));
        if (text.size() > kMaxStateBytes)
            return {ReadOutcome::corrupt, "it is larger than " + std::to_string(kMaxStateBytes >> 20) + " MiB"};
    }
    return {ReadOutcome::ok, std::move(text)};
}

/// Renames a state file we cannot use to `<path>.<why>-<unix s>[-n]`: kept for a post-mortem,
/// out of the way of the next save. Returns the phrase for the log message.
std::string move_aside(const std::filesystem::path& path, std::string_view why, std::int64_t now_unix_ns,
                       std::optional<std::filesystem::path>& moved_to) {
    const std::string base = path.string() + "." + std::string(why) + "-" + std::to_string(now_unix_ns / 1'000'000'000);
    std::string aside = base;
    for (int i = 1; i < 1000; ++i) {
        struct stat st {};
        if (::lstat(aside.c_str(), &st) != 0 && errno == ENOENT) break;
        aside = base + "-" + std::to_string(i);
    }
    if (::rename(path.c_str(), aside.c_str()) != 0)
        return "could not move it aside to " + aside + " (" + std::strerror(errno) + "), so the next save replaces it";
    moved_to = aside;
    return "kept as " + aside;
}

}  // namespace

// ---- state ---------------------------------------------------------------------------------

void record_calibration(CalibrationState& state, const calib::CalibrationResult& result, std::int64_t unix_ns,
                        json quality) {
    state.installation = result.installation;
    state.covariance_params = result.covariance_params;
    state.covariance = result.covariance;
    state.unix_ns = unix_ns;
    state.pipeline = result.pipeline;
    state.quality = quality.is_object() ? std::move(quality) : json::object();
}

void append_alpha(CalibrationState& state, AlphaRecord record, std::size_t limit) {
    state.alpha_history.push_back(std::move(record));
    while (state.alpha_history.size() > limit) state.alpha_history.pop_front();
}

std::string iso8601_utc(std::int64_t unix_ns) {
    constexpr std::int64_t kNsPerS = 1'000'000'000;
    std::int64_t seconds = unix_ns / kNsPerS;
    std::int64_t nanos = unix_ns % kNsPerS;
    if (nanos < 0) {  // floor, so times before 1970 still print a positive fraction
        nanos += kNsPerS;
        seconds -= 1;
    }
    const std::time_t t = static_cast<std::time_t>(seconds);
    std::tm tm{};
    if (::gmtime_r(&t, &tm) == nullptr) return "invalid-time";
    char out[64];
    std::snprintf(out, sizeof out, "%04d-%02d-%02dT%02d:%02d:%02d.%09lldZ", tm.tm_year + 1900, tm.tm_mon + 1,
                  tm.tm_mday, tm.tm_hour, tm.tm_min, tm.tm_sec, static_cast<long long>(nanos));
    return out;
}

std::int64_t unix_now_ns() {
    return std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::system_clock::now().time_since_epoch())
        .count();
}

Result<json> state_to_json(const CalibrationState& s, std::int64_t saved_unix_ns) {
    if (!calib::is_finite(s.installation)) return r2d::fail("the installation holds a non-finite value");
    if (s.installation.tilt_axis.norm() == 0.0) return r2d::fail("the installation's tilt_axis is zero");
    const auto n = static_cast<Eigen::Index>(s.covariance_params.size());
    if (s.covariance.rows() != n || s.covariance.cols() != n)
        return r2d::fail("the covariance is " + std::to_string(s.covariance.rows()) + "x" + std::to_string(s.covariance.cols()) +
               " but names " + std::to_string(n) + " parameters");
    if (!s.covariance.allFinite()) return r2d::fail("the covariance holds a non-finite value");
    if (!s.quality.is_object()) return r2d::fail("the quality summary is not a JSON object");

    json names = json::array();
    for (calib::Param p : s.covariance_params) names.push_back(std::string(calib::name(p)));
    json matrix = json::array();
    for (Eigen::Index r = 0; r < n; ++r) {
        json row = json::array();
        for (Eigen::Index c = 0; c < n; ++c) row.push_back(s.covariance(r, c));
        matrix.push_back(std::move(row));
    }
    json history = json::array();
    for (const AlphaRecord& a : s.alpha_history) {
        if (a.accepted && !(std::isfinite(a.alpha_rad) && std::isfinite(a.sigma_rad)))
            return r2d::fail("an accepted alpha estimate at " + iso8601_utc(a.unix_ns) + " has no finite value");
        history.push_back({{"time", iso8601_utc(a.unix_ns)},
                           {"unix_ns", a.unix_ns},
                           {"sweep", a.sweep_id},
                           {"alpha_rad", number_or_null(a.alpha_rad)},
                           {"sigma_rad", number_or_null(a.sigma_rad)},
                           {"accepted", a.accepted},
                           {"reason", a.reason}});
    }
    json out{{"format", kStateFormat},
                {"version", kStateVersion},
                {"saved", {{"time", iso8601_utc(saved_unix_ns)}, {"unix_ns", saved_unix_ns}}},
                {"calibration",
                 {{"pipeline", s.pipeline},
                  {"time", iso8601_utc(s.unix_ns)},
                  {"unix_ns", s.unix_ns},
                  {"installation", calib::installation_json(s.installation)},
                  {"covariance", {{"params", std::move(names)}, {"matrix", std::move(matrix)}}},
                  {"quality", s.quality}}},
                {"alpha_history", std::move(history)}};
    if (s.online_alpha) {
        Result<json> online = online_alpha_json(*s.online_alpha);
        if (!online) return r2d::fail(online.error().message);
        out["online_alpha"] = std::move(*online);
    }
    return out;
}

Result<CalibrationState> state_from_json(const json& j, std::size_t history_limit) {
    try {
        if (!j.is_object()) return r2d::fail("not a JSON object");
        const auto format = j.find("format");
        if (format == j.end() || !format->is_string() || format->get<std::string>() != kStateFormat)
            return r2d::fail("not an " + std::string(kStateFormat) + " file (\"format\" is missing or different)");
        const auto version = j.find("version");
        if (version == j.end() || !version->is_number_integer()) return r2d::fail("\"version\" is missing or not an integer");
        const std::int64_t v = version->get<std::int64_t>();
        if (v > kStateVersion)
            return r2d::fail("version " + std::to_string(v) + " is newer than this daemon reads (" + std::to_string(kStateVersion) + ")");
        if (v != kStateVersion) return r2d::fail("version " + std::to_string(v) + " is not supported");

        only_keys(j, "state", {"format", "version", "saved", "calibration", "alpha_history", "online_alpha"});
        if (const auto saved = j.find("saved"); saved != j.end()) {
            if (!saved->is_object()) bad("state.saved is not an object");
            only_keys(*saved, "saved", {"time", "unix_ns"});
            optional_time(*saved, "saved");
            (void)int64_member(*saved, "saved", "unix_ns");
        }

        CalibrationState s;
        const json& cal = object_member(j, "state", "calibration");
        only_keys(cal, "calibration", {"pipeline", "time", "unix_ns", "installation", "covariance", "quality"});
        optional_time(cal, "calibration");
        s.pipeline = string_member(cal, "calibration", "pipeline");
        s.unix_ns = int64_member(cal, "calibration", "unix_ns");
        s.installation = read_installation(member(cal, "calibration", "installation"), "calibration.installation");
        read_covariance(object_member(cal, "calibration", "covariance"), "calibration.covariance", s);
        s.quality = object_member(cal, "calibration", "quality");

        const json& history = member(j, "state", "alpha_history");
        if (!history.is_array()) bad("alpha_history is not an array");
        // Only the newest entries are kept (the limit may have been lowered since the save), but
        // every entry must be valid: a bad one anywhere means the file is not what we wrote.
        const std::size_t first = history.size() > history_limit ? history.size() - history_limit : 0;
        for (std::size_t i = 0; i < history.size(); ++i) {
            AlphaRecord a = read_alpha(history[i], "alpha_history[" + std::to_string(i) + "]");
            if (i >= first) s.alpha_history.push_back(std::move(a));
        }
        if (const auto online = j.find("online_alpha"); online != j.end()) s.online_alpha = read_online_alpha(*online);
        return s;
    } catch (const Bad& b) {
        return r2d::fail(b.what);
    } catch (const std::exception& e) {  // a nlohmann type error we did not foresee: still no crash
        return r2d::fail(std::string("unexpected content: ") + e.what());
    }
}

// ---- the store -----------------------------------------------------------------------------

std::string_view to_string(StateStore::Source s) noexcept {
    switch (s) {
        case StateStore::Source::file: return "file";
        case StateStore::Source::missing: return "missing";
        case StateStore::Source::unreadable: return "unreadable";
        case StateStore::Source::corrupt: return "corrupt";
    }
    return "?";
}

Result<CalibrationState> state_from_text(std::string_view text, std::size_t history_limit) {
    if (text.find_first_not_of(" \t\r\n") == std::string_view::npos)
        return r2d::fail(std::string(text.empty() ? "it is empty" : "it holds only white space"));
    // The depth is checked before parsing: copying the quality summary recurses once per
    // level, and a file deep enough would crash every start.
    auto parsed = text::parse_json_bounded(text, kMaxStateDepth);
    if (!parsed) {
        const text::JsonTextError& error = parsed.error();
        return r2d::fail((error.kind == text::JsonTextError::Kind::too_deep ? "it is " : "not valid JSON: ") + error.message);
    }
    try {
        return state_from_json(*parsed, history_limit);
    } catch (const json::exception& e) {
        return r2d::fail(std::string("not valid JSON: ") + e.what());
    }
}

StateStore::StateStore(Options options) : options_(std::move(options)), path_(options_.directory / options_.file_name) {
    while (options_.defaults.alpha_history.size() > options_.alpha_history_limit) options_.defaults.alpha_history.pop_front();
}

StateStore::Loaded StateStore::load(std::int64_t now_unix_ns) const {
    // Temporaries of a save that was interrupted (crash, power cut) are useless: the rename
    // never happened, so the state file is still the previous one.
    {
        std::error_code ec;
        const std::string prefix = temporary_prefix(path_);
        for (std::filesystem::directory_iterator it(options_.directory, ec), end; !ec && it != end; it.increment(ec)) {
            const std::string name = it->path().filename().string();
            if (name.rfind(prefix, 0) != 0) continue;
            std::error_code rm;
            if (std::filesystem::remove(it->path(), rm)) state_log().info("removed " + it->path().string() + ", left by an interrupted save");
        }
    }

    Loaded out;
    out.state = options_.defaults;
    const ReadOutcome read = read_state_file(path_);
    std::string problem;
    switch (read.kind) {
        case ReadOutcome::missing:
            out.source = Source::missing;
            out.message = "no state file at " + path_.string() + ": starting from the default calibration";
            state_log().info(out.message);
            return out;
        case ReadOutcome::unreadable: {
            out.source = Source::unreadable;
            const std::string kept = move_aside(path_, "unreadable", now_unix_ns, out.moved_aside);
            out.message = "cannot read the state file " + path_.string() + " (" + read.text +
                          "): starting from the default calibration; " + kept;
            state_log().warn(out.message);
            return out;
        }
        case ReadOutcome::corrupt:
            problem = read.text;
            break;
        case ReadOutcome::ok: {
            auto parsed = state_from_text(read.text, options_.alpha_history_limit);
            if (parsed) {
                out.state = std::move(*parsed);
                out.source = Source::file;
                return out;
            }
            problem = parsed.error().message;
            break;
        }
    }

    out.source = Source::corrupt;
    const std::string kept = move_aside(path_, "corrupt", now_unix_ns, out.moved_aside);
    out.message = "the state file " + path_.string() + " is unusable (" + problem +
                  "): starting from the default calibration; " + kept;
    state_log().warn(out.message);
    return out;
}

std::optional<FileError> StateStore::save(const CalibrationState& state, std::int64_t now_unix_ns) const {
    CalibrationState trimmed;
    const CalibrationState* s = &state;
    if (state.alpha_history.size() > options_.alpha_history_limit) {
        trimmed = state;
        while (trimmed.alpha_history.size() > options_.alpha_history_limit) trimmed.alpha_history.pop_front();
        s = &trimmed;
    }
    auto j = state_to_json(*s, now_unix_ns);
    if (!j)
        return FileError{std::make_error_code(std::errc::invalid_argument), path_.string() + ": not saved: " + j.error().message};
    // replace: a reason string with invalid UTF-8 must not make dump() throw.
    const std::string text = j->dump(2, ' ', false, json::error_handler_t::replace) + "\n";
    return write_file_atomically(path_, text, 0644);
}

void StateStore::append_alpha(CalibrationState& state, AlphaRecord record) const {
    daemon::append_alpha(state, std::move(record), options_.alpha_history_limit);
}

}  // namespace r2d::daemon
