// r2dctl: the command-line client of r2dlidard (docs/protocol.md), like gpsctl and gpspipe.
//
//   r2dctl [--socket PATH | --tcp HOST:PORT] [--timeout S] <command>
//     status | devices | config            the daemon's object, pretty JSON (--compact: one line)
//     watch [--scans] [--sweeps] [--status] [--events] [--fields x,y,z] [-n N]
//                                          NDJSON to stdout, one object per line (CLOUD headers;
//                                          payloads are skipped); -n stops after N clouds
//     mode [idle|capture|calibrate] [--speed DEG_S]
//     calibrate [--sweeps N] [--wait] | calibrate --query | calibrate --cancel
//                                          --wait follows the progress (a bar on a terminal)
//                                          until the result
//     ptu goto [--pan DEG] [--tilt DEG] [--speed DEG_S] | ptu halt
//     record (--sweeps N | --scans N | --seconds S) -o FILE.ply|FILE.pcd [--ascii] [--fields ...]
//            [--no-gaps]                   N 360° sweeps (both halves, from the next front
//                                          half), N scans or S seconds of scans, streamed into
//                                          one PLY or PCD v0.7 file (binary unless --ascii);
//                                          SIGINT/SIGTERM end it with what was recorded
//
// Exit codes: 0 done; 1 the daemon refused (its ERROR on stderr), a calibration failed, or the
// file could not be written; 2 bad usage; 3 cannot connect, or the connection broke; 4 no answer
// in time or a reply that is not the protocol; 5 record --no-gaps met a gap; 128 + the signal
// number: record interrupted before anything was recorded (docs/r2dctl.md).
#include "r2d/client/cloud_files.hpp"
#include "r2d/client/connection.hpp"
#include "r2d/common/cli.hpp"
#include "r2d/common/json_text.hpp"
#include "r2d/common/text.hpp"

#include <fcntl.h>
#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <csignal>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <optional>
#include <span>
#include <string>
#include <variant>

namespace rc = r2d::client;
using r2d::Result;

namespace {

enum Exit : int { ok = 0, refused = 1, usage = 2, connection = 3, protocol = 4, gaps = 5 };

struct Options {
    std::string socket_path{rc::default_socket_path};
    std::string tcp;
    std::optional<r2d::text::HostPort> tcp_endpoint;  ///< --tcp, parsed
    double timeout_s = 5.0;
    bool compact = false;
};

[[nodiscard]] std::chrono::milliseconds timeout_of(const Options& o) {
    return std::chrono::milliseconds(static_cast<long long>(o.timeout_s * 1000.0));
}

rc::Connection connect(const Options& o) {
    if (!o.tcp_endpoint) return rc::Connection::connect_unix(o.socket_path, timeout_of(o));
    return rc::Connection::connect_tcp(o.tcp_endpoint->host, o.tcp_endpoint->port, timeout_of(o));
}

/// Writes one line to stdout; false when stdout is gone (a closed pipe: `r2dctl watch | head`).
bool emit(const std::string& line) {
    if (std::fwrite(line.data(), 1, line.size(), stdout) != line.size() || std::fputc('\n', stdout) == EOF) return false;
    return std::fflush(stdout) == 0;
}

void print(const Options& o, const nlohmann::json& j) {
    emit(o.compact ? rc::dump_line(j) : j.dump(2, ' ', false, nlohmann::json::error_handler_t::replace));
}

/// Prints an ERROR reply on stderr; returns the exit code for it.
int refused_by_daemon(const rc::Message& m) {
    std::cerr << "r2dctl: the daemon refused: " << m.json.value("message", m.json.value("reason", std::string("?"))) << '\n';
    return Exit::refused;
}

/// Sends a request and prints the answer (without the id).
int simple(const Options& o, const rc::Request& r) {
    rc::Connection c = connect(o);
    rc::Message m = c.request(r, timeout_of(o));
    if (m.cls == "ERROR") return refused_by_daemon(m);
    m.json.erase("id");
    print(o, m.json);
    return Exit::ok;
}

int watch(const Options& o, const rc::WatchRequest& w, std::uint64_t clouds) {
    rc::Connection c = connect(o);
    const rc::Message answer = c.request(w, timeout_of(o));
    if (answer.cls == "ERROR") return refused_by_daemon(answer);
    std::uint64_t seen = 0;
    for (;;) {
        const rc::Message m = c.read();
        if (!emit(rc::dump_line(m.json))) return Exit::ok;  // the reader went away
        if (m.cloud && clouds > 0 && ++seen >= clouds) return Exit::ok;
    }
}

void draw_progress(double fraction, const std::string& stage) {
    constexpr int width = 30;
    const int filled = static_cast<int>(std::clamp(fraction, 0.0, 1.0) * width + 0.5);
    std::fprintf(stderr, "\r[%s%s] %3.0f%% %-24s", std::string(static_cast<std::size_t>(filled), '#').c_str(),
                 std::string(static_cast<std::size_t>(width - filled), '-').c_str(), fraction * 100.0, stage.c_str());
    std::fflush(stderr);
}

/// The result's parameters as a table, with the simulator's truth beside them when `truth` is an
/// r2dsim rig-truth document ({"installation": {"alpha_deg", "gamma_deg", "psi_deg", "t_mm",
/// "range_offset_mm", "latency_ms", ...}}).
void print_summary(const nlohmann::json& result, const nlohmann::json* truth) {
    const nlohmann::json& params = result.contains("parameters") ? result["parameters"] : nlohmann::json::object();
    std::printf("%s calibration in %.1f s\n", result.value("pipeline", std::string("?")).c_str(), result.value("seconds", 0.0));
    std::printf("  %-8s %14s %12s %5s", "param", "estimate", "sigma", "unit");
    if (truth) std::printf(" %12s %12s", "truth", "error");
    std::printf("\n");
    const auto truth_of = [&](const std::string& name) -> std::optional<double> {
        if (!truth || !truth->contains("installation")) return std::nullopt;
        const nlohmann::json& in = (*truth)["installation"];
        const auto number = [&](const char* key, int index = -1) -> std::optional<double> {
            if (!in.contains(key)) return std::nullopt;
            const nlohmann::json& v = index < 0 ? in[key] : in[key].at(static_cast<std::size_t>(index));
            return v.is_number() ? std::optional<double>(v.get<double>()) : std::nullopt;
        };
        if (name == "alpha") return number("alpha_deg");
        if (name == "gamma") return number("gamma_deg");
        if (name == "tx") return number("t_mm", 0);
        if (name == "ty") return number("t_mm", 1);
        if (name == "drho") return number("range_offset_mm");
        if (name == "latency") return number("latency_ms");
        return std::nullopt;
    };
    for (const char* name : {"alpha", "gamma", "tx", "ty", "drho", "latency"}) {
        if (!params.contains(name)) continue;
        const nlohmann::json& p = params[name];
        const bool estimated = p.value("estimated", false) && p.value("observable", true);
        std::printf("  %-8s %14.4f %12s %5s", name, p.value("value", 0.0),
                    estimated ? ("± " + std::to_string(p.value("sigma", 0.0)).substr(0, 8)).c_str()
                              : (p.value("observable", true) ? "held" : "unobservable"),
                    p.value("unit", std::string()).c_str());
        if (const auto t = truth_of(name)) std::printf(" %12.4f %+12.4f", *t, p.value("value", 0.0) - *t);
        std::printf("\n");
    }
    if (result.contains("metrics") && result["metrics"].contains("ceiling")) {
        const nlohmann::json& c = result["metrics"]["ceiling"]["stats"];
        std::printf("  ceiling: mean |dev| %.2f mm, RMS %.2f mm, %.1f%% within ±15 mm, systematic %.2f mm\n",
                    c.value("mean_abs_dev_mm", 0.0), c.value("rms_mm", 0.0), c.value("within_15mm_pct", 0.0),
                    c.value("systematic_rms_mm", 0.0));
    }
}

int calibrate(const Options& o, const rc::CalibrateRequest& r, bool wait, bool summary, const std::string& truth_path) {
    std::optional<nlohmann::json> truth;
    if (!truth_path.empty()) {
        // A rig-truth file is a few kB, two or three levels deep.
        auto read = r2d::text::read_json_file(truth_path, 1u << 20, 32);
        if (!read) {
            std::cerr << "r2dctl: " << truth_path << ": " << read.error().message << '\n';
            return Exit::usage;
        }
        nlohmann::json& t = *read;
        if (!t.is_object() || !t.contains("installation")) {
            std::cerr << "r2dctl: " << truth_path << " is not an r2dsim rig-truth file\n";
            return Exit::usage;
        }
        truth = std::move(t);
    }
    rc::Connection c = connect(o);
    if (wait) {
        rc::WatchRequest w;
        w.events = true;
        const rc::Message answer = c.request(w, timeout_of(o));
        if (answer.cls == "ERROR") return refused_by_daemon(answer);
    }
    rc::Message m = c.request(r, timeout_of(o));
    if (m.cls == "ERROR") return refused_by_daemon(m);
    m.json.erase("id");
    if (!wait) {
        print(o, m.json);
        return Exit::ok;
    }
    const bool bar = ::isatty(STDERR_FILENO) == 1;
    for (;;) {
        const rc::Message e = c.read();  // a calibration takes minutes: no timeout
        if (e.cls != "CALIBRATE") continue;
        const std::string state = e.json.value("state", std::string());
        if (state == "progress") {
            const double fraction = e.json.contains("progress") && e.json["progress"].is_number() ? e.json["progress"].get<double>() : 0.0;
            if (bar) draw_progress(fraction, e.json.value("stage", std::string()));
            else std::cerr << rc::dump_line(e.json) << '\n';
            continue;
        }
        if (state == "result" || state == "failed" || state == "cancelled") {
            if (bar) std::fputc('\n', stderr);
            if ((summary || truth) && state == "result") print_summary(e.json, truth ? &*truth : nullptr);
            else print(o, e.json);
            return state == "result" && e.json.value("accepted", true) ? Exit::ok : Exit::refused;
        }
    }
}

struct RecordOptions {
    std::uint64_t sweeps = 0;
    std::uint64_t scans = 0;
    double seconds = 0.0;
    std::string output;
    bool ascii = false;
    bool no_gaps = false;
};

/// SIGINT and SIGTERM during a recording: the first one asks the loop to stop (through a
/// self-pipe, so a blocked read wakes at once) and restores the default action, so a second one
/// ends the process there and then.
class StopSignals {
public:
    StopSignals() {
        if (::pipe2(pipe_, O_CLOEXEC | O_NONBLOCK) != 0) throw rc::ClientError(rc::ClientError::Kind::io, std::string("pipe: ") + std::strerror(errno));
        wake_write_fd = pipe_[1];
        received = 0;
        struct sigaction sa{};
        sa.sa_handler = &StopSignals::handle;
        sigemptyset(&sa.sa_mask);
        sa.sa_flags = SA_RESETHAND | SA_RESTART;
        ::sigaction(SIGINT, &sa, &old_int_);
        ::sigaction(SIGTERM, &sa, &old_term_);
    }
    StopSignals(const StopSignals&) = delete;
    StopSignals& operator=(const StopSignals&) = delete;
    ~StopSignals() {
        ::sigaction(SIGINT, &old_int_, nullptr);
        ::sigaction(SIGTERM, &old_term_, nullptr);
        wake_write_fd = -1;
        ::close(pipe_[0]);
        ::close(pipe_[1]);
    }
    [[nodiscard]] int wake_fd() const noexcept { return pipe_[0]; }
    /// The signal received, or 0.
    [[nodiscard]] static int signal() noexcept { return received; }

private:
    static void handle(int sig) {
        const int saved = errno;
        received = sig;
        const char byte = 1;
        [[maybe_unused]] const ssize_t n = ::write(wake_write_fd, &byte, 1);
        errno = saved;
    }
    static inline volatile std::sig_atomic_t received = 0;
    static inline volatile std::sig_atomic_t wake_write_fd = -1;
    int pipe_[2] = {-1, -1};
    struct sigaction old_int_{};
    struct sigaction old_term_{};
};

/// How a recording ended.
enum class Ending : std::uint8_t { done, interrupted, gap, broken, write_failed };

/// One recording's bookkeeping: what is written, what is held back, what was lost, and why it
/// ended.
class Recording {
public:
    Recording(const RecordOptions& r, rc::CloudFileWriter& writer) : r_(r), writer_(writer) {}

    /// Takes one message from the daemon; false when the recording ends with it.
    bool take(const rc::Message& m);
    void interrupted() { ending_ = Ending::interrupted; }
    void broken(const rc::ClientError& e) {
        ending_ = Ending::broken;
        why_ = e.what();
        broken_code_ = e.kind() == rc::ClientError::Kind::protocol ? Exit::protocol : Exit::connection;
    }
    /// Closes the file when it holds anything worth keeping, prints the summary; the exit code.
    int finish(double seconds);

private:
    bool take_dropped(const rc::Message& m);
    bool take_half(const rc::Message& m);
    bool write(std::span<const rc::Point> pts);
    void print_counts(bool written) const;
    int exit_code(bool written, double seconds) const;
    [[nodiscard]] bool by_sweeps() const { return r_.sweeps > 0; }

    const RecordOptions& r_;
    rc::CloudFileWriter& writer_;
    std::uint64_t clouds_ = 0;          // written: scans, or half sweeps (in pairs)
    std::uint64_t dropped_frames_ = 0;  // DROPPED reports, summed
    std::uint64_t gap_frames_ = 0;      // of those, reported after the first cloud was written or held
    std::uint64_t incomplete_ = 0;      // half sweeps the daemon marked incomplete, skipped
    std::uint64_t held_discarded_ = 0;  // complete front halves thrown away (a drop, or the end, before their followed half)
    std::vector<rc::Point> pending_;    // the front half of the sweep being recorded
    bool have_front_ = false;
    std::uint64_t front_sweep_ = 0;
    Ending ending_ = Ending::done;
    std::string why_;  // for broken and write_failed
    int broken_code_ = Exit::connection;
};

bool Recording::write(std::span<const rc::Point> pts) {
    if (Result<> appended = writer_.append(pts); !appended) {
        ending_ = Ending::write_failed;
        why_ = appended.error().message;
        return false;
    }
    return true;
}

bool Recording::take(const rc::Message& m) {
    if (m.cls == "DROPPED" && !take_dropped(m)) return false;
    if (!m.cloud) return true;
    if (by_sweeps()) return take_half(m);
    if (!write(m.cloud->points())) return false;
    ++clouds_;
    return !(r_.scans > 0 && clouds_ >= r_.scans);
}

bool Recording::take_dropped(const rc::Message& m) {
    const auto frames = m.json.value("frames", std::uint64_t{0});
    dropped_frames_ += frames;
    const bool in_file = clouds_ > 0 || have_front_;
    if (in_file) gap_frames_ += frames;
    std::cerr << "r2dctl record: the daemon dropped " << frames << " frames (r2dctl read too slowly)"
              << (in_file ? ": the file has a gap here\n" : ", before the first recorded cloud\n");
    if (have_front_) ++held_discarded_;  // a sweep with a dropped half is not whole
    pending_.clear();
    have_front_ = false;
    if (in_file && r_.no_gaps) {
        ending_ = Ending::gap;
        return false;
    }
    return true;
}

/// Whole sweeps only: a complete front half, then the complete followed half of the same sweep.
/// A half the daemon marked incomplete (a fault, a mode or tilt change) makes its sweep unusable:
/// it is skipped and counted, and the next front half starts over.
bool Recording::take_half(const rc::Message& m) {
    const rc::CloudHeader& h = m.cloud->header;
    if (h.half == rc::SweepHalf::front) {
        if (have_front_) ++held_discarded_;  // its followed half never came
        pending_.clear();
        have_front_ = h.complete;
        if (!h.complete) ++incomplete_;
        if (!have_front_) return true;
        front_sweep_ = h.sweep_id;
        pending_ = m.cloud->points();
        return true;
    }
    if (!have_front_ || h.sweep_id != front_sweep_) return true;  // the followed half of a sweep under way
    have_front_ = false;
    if (!h.complete) {
        ++incomplete_;
        pending_.clear();
        return true;
    }
    if (!write(pending_) || !write(m.cloud->points())) return false;
    pending_.clear();
    clouds_ += 2;
    return clouds_ < 2 * r_.sweeps;
}

int Recording::finish(double seconds) {
    if (have_front_) ++held_discarded_;  // interrupted or broken between the halves of a sweep
    // Something recorded is kept whatever ended the run, except a failing disk; a run that
    // completed keeps its file even when empty (--seconds with no scan arriving).
    bool written = false;
    if (ending_ != Ending::write_failed && (clouds_ > 0 || ending_ == Ending::done)) {
        if (Result<> finished = writer_.finish(); !finished) {
            ending_ = Ending::write_failed;
            why_ = finished.error().message;
        } else {
            written = true;
        }
    }
    if (ending_ == Ending::write_failed) std::cerr << "r2dctl record: " << why_ << '\n';
    print_counts(written);
    return exit_code(written, seconds);
}

void Recording::print_counts(bool written) const {
    const char* unit = by_sweeps() ? " half sweeps" : " scans";
    if (written)
        std::cerr << "r2dctl record: " << writer_.points() << " points from " << clouds_ << unit << " written to " << r_.output << '\n';
    else
        std::cerr << "r2dctl record: nothing written to " << r_.output << " (" << clouds_ << unit << " recorded)\n";
    std::cerr << "r2dctl record: " << dropped_frames_ << " frames dropped by the daemon";
    if (gap_frames_ > 0) std::cerr << ": the file has gaps (" << gap_frames_ << " frames missing between recorded ones)\n";
    else if (dropped_frames_ > 0) std::cerr << ", all before the first recorded cloud: no gaps\n";
    else std::cerr << ": no gaps\n";
    std::cerr << "r2dctl record: " << incomplete_ << " incomplete half sweeps skipped";
    if (held_discarded_ > 0) std::cerr << ", " << held_discarded_ << " front halves discarded without their followed half";
    std::cerr << '\n';
}

int Recording::exit_code(bool written, double seconds) const {
    switch (ending_) {
    case Ending::done: return Exit::ok;
    case Ending::write_failed: return Exit::refused;
    case Ending::interrupted: {
        const int sig = StopSignals::signal();
        std::cerr << "r2dctl record: interrupted by " << (sig == SIGINT ? "SIGINT" : "SIGTERM") << " after " << std::fixed << std::setprecision(1)
                  << seconds << " s"
                  << (written ? (by_sweeps() ? ": the file holds the whole sweeps recorded until then\n" : ": the file holds the whole scans recorded until then\n")
                              : ": nothing recorded\n");
        return written ? Exit::ok : 128 + sig;
    }
    case Ending::gap:
        std::cerr << "r2dctl record: stopped at the first gap (--no-gaps)"
                  << (written ? ": the file holds the gap-free part recorded before it\n" : "\n");
        return Exit::gaps;
    case Ending::broken:
        std::cerr << "r2dctl record: " << why_ << (written ? ": the file holds what was recorded until then\n" : "\n");
        return broken_code_;
    }
    return Exit::ok;
}

int record(const Options& o, const RecordOptions& r, rc::FieldSet fields) {
    const bool ply = r.output.size() > 4 && r.output.ends_with(".ply");
    const bool pcd = r.output.size() > 4 && r.output.ends_with(".pcd");
    if (!ply && !pcd) {
        std::cerr << "r2dctl record: the output must end in .ply or .pcd\n";
        return Exit::usage;
    }
    // Before connecting: an output that cannot be written is known before anything is recorded.
    auto opened = rc::CloudFileWriter::open(r.output, ply ? rc::CloudFileFormat::ply : rc::CloudFileFormat::pcd, !r.ascii, fields);
    if (!opened) {
        std::cerr << "r2dctl record: " << opened.error().message << '\n';
        return Exit::refused;
    }
    Recording recording(r, *opened);
    const StopSignals stop;
    const auto started = std::chrono::steady_clock::now();

    rc::Connection c = connect(o);
    rc::WatchRequest w;
    w.sweeps = r.sweeps > 0;
    w.scans = !w.sweeps;
    w.fields = fields;
    const rc::Message answer = c.request(w, timeout_of(o));
    if (answer.cls == "ERROR") return refused_by_daemon(answer);

    const auto end = started + std::chrono::duration_cast<std::chrono::steady_clock::duration>(std::chrono::duration<double>(r.seconds));
    for (;;) {
        if (StopSignals::signal() != 0) {
            recording.interrupted();
            break;
        }
        rc::Connection::Timeout left;
        if (r.seconds > 0) {
            left = std::chrono::duration_cast<std::chrono::milliseconds>(end - std::chrono::steady_clock::now());
            if (left->count() <= 0) break;
        }
        std::optional<rc::Message> m;
        try {
            m = c.read_for(left, stop.wake_fd());
        } catch (const rc::ClientError& e) {
            recording.broken(e);
            break;
        }
        if (!m) continue;  // a signal (checked above) or the end of --seconds
        if (!recording.take(*m)) break;
    }
    return recording.finish(std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count());
}

/// The field set named on the command line (all when none), or std::nullopt after a message.
std::optional<rc::FieldSet> parse_fields(const std::vector<std::string>& names) {
    if (names.empty()) return rc::FieldSet::all();
    rc::FieldSet set;
    for (const std::string& name : names) {
        const auto f = rc::field_from_name(name);
        if (!f) {
            std::cerr << "r2dctl: unknown field '" << name << "' (known: x, y, z, intensity, t, scan, beam)\n";
            return std::nullopt;
        }
        set.insert(*f);
    }
    return set;
}

/// The subcommands, and what their options hold once parsed.
struct Commands {
    r2d::cli::App* status = nullptr;
    r2d::cli::App* devices = nullptr;
    r2d::cli::App* config = nullptr;

    r2d::cli::App* watch = nullptr;
    rc::WatchRequest watch_request;
    std::vector<std::string> watch_fields;
    std::uint64_t clouds = 0;

    r2d::cli::App* mode = nullptr;
    std::string mode_name;
    std::optional<double> speed;

    r2d::cli::App* calibrate = nullptr;
    std::optional<int> sweeps;
    bool wait = false, query = false, cancel = false, summary = false;
    std::string truth_path;

    r2d::cli::App* ptu_goto = nullptr;
    r2d::cli::App* ptu_halt = nullptr;
    rc::PtuRequest go{rc::PtuAction::go_to, {}, {}, {}};

    r2d::cli::App* record = nullptr;
    RecordOptions rec;
    std::vector<std::string> record_fields;
};

void add_watch(r2d::cli::App& app, Commands& c) {
    c.watch = app.add_subcommand("watch", "stream the daemon's objects as NDJSON (CLOUD headers, payloads skipped)");
    rc::WatchRequest& w = c.watch_request;
    c.watch->add_flag("--scans", w.scans, "a CLOUD per scan");
    c.watch->add_flag("--sweeps", w.sweeps, "a CLOUD per half sweep");
    c.watch->add_flag("--status", w.status, "pushed STATUS objects");
    c.watch->add_flag("--events", w.events, "calibration, bias and device events");
    c.watch->add_option("--fields", c.watch_fields, "point fields (x,y,z,intensity,t,scan,beam)")->delimiter(',');
    c.watch->add_option("-n,--count", c.clouds, "stop after this many clouds (0: never)");
}

void add_mode(r2d::cli::App& app, Commands& c) {
    c.mode = app.add_subcommand("mode", "set the mode and/or the pan speed");
    c.mode->add_option("mode", c.mode_name, "idle, capture or calibrate")->check(r2d::cli::one_of({"idle", "capture", "calibrate"}));
    c.mode->add_option("--speed", c.speed, "continuous pan speed, deg/s");
}

void add_calibrate(r2d::cli::App& app, Commands& c) {
    c.calibrate = app.add_subcommand("calibrate", "start a calibration (or query or cancel one)");
    c.calibrate->add_option("--sweeps", c.sweeps, "360 degree sweeps to record (1..100)");
    auto* wait_flag = c.calibrate->add_flag("--wait", c.wait, "follow the progress until the result");
    auto* query_flag = c.calibrate->add_flag("--query", c.query, "the calibration's state");
    auto* cancel_flag = c.calibrate->add_flag("--cancel", c.cancel, "cancel the running calibration");
    auto* summary_flag = c.calibrate->add_flag("--summary", c.summary, "with --wait: print the result as a table");
    auto* truth_option = c.calibrate->add_option("--truth", c.truth_path,
                                                 "with --wait: a simulator's rig truth (r2dsim --rig-truth) to print beside the result");
    summary_flag->needs(wait_flag);
    truth_option->needs(wait_flag);
    query_flag->excludes(cancel_flag)->excludes(wait_flag);
    cancel_flag->excludes(wait_flag);
}

void add_ptu(r2d::cli::App& app, Commands& c) {
    auto* ptu_cmd = app.add_subcommand("ptu", "move or halt the pan-tilt unit");
    ptu_cmd->require_subcommand(1);
    c.ptu_goto = ptu_cmd->add_subcommand("goto", "go to a pan and/or tilt angle");
    c.ptu_goto->add_option("--pan", c.go.pan_deg, "pan, degrees");
    c.ptu_goto->add_option("--tilt", c.go.tilt_deg, "tilt, degrees");
    c.ptu_goto->add_option("--speed", c.go.speed_deg_s, "slew speed, deg/s");
    c.ptu_halt = ptu_cmd->add_subcommand("halt", "stop both axes");
}

void add_record(r2d::cli::App& app, Commands& c) {
    c.record = app.add_subcommand("record", "record sweeps or scans to a PLY or PCD file");
    RecordOptions& rec = c.rec;
    auto* rec_sweeps = c.record->add_option("--sweeps", rec.sweeps, "360 degree sweeps (both halves)")->check(r2d::cli::positive());
    auto* rec_scans = c.record->add_option("--scans", rec.scans, "scans")->check(r2d::cli::positive());
    auto* rec_seconds = c.record->add_option("--seconds", rec.seconds, "seconds of scans")->check(r2d::cli::positive());
    rec_sweeps->excludes(rec_scans)->excludes(rec_seconds);
    rec_scans->excludes(rec_seconds);
    c.record->add_option("-o,--output", rec.output, "FILE.ply or FILE.pcd")->required();
    c.record->add_flag("--ascii", rec.ascii, "ASCII instead of binary");
    c.record->add_option("--fields", c.record_fields, "point fields (default all)")->delimiter(',');
    c.record->add_flag("--no-gaps", rec.no_gaps, "stop at the first frame the daemon drops and exit 5 (the file keeps the gap-free part)");
}

int run_watch(const Options& o, Commands& c) {
    const auto set = parse_fields(c.watch_fields);
    if (!set) return Exit::usage;
    rc::WatchRequest& w = c.watch_request;
    w.fields = *set;
    if (!w.scans && !w.sweeps && !w.status && !w.events) {
        std::cerr << "r2dctl watch: name at least one of --scans, --sweeps, --status, --events\n";
        return Exit::usage;
    }
    return watch(o, w, c.clouds);
}

int run_mode(const Options& o, const Commands& c) {
    rc::ModeRequest m;
    if (!c.mode_name.empty())
        m.mode = c.mode_name == "idle" ? rc::Mode::idle : c.mode_name == "capture" ? rc::Mode::capture : rc::Mode::calibrate;
    m.speed_deg_s = c.speed;
    if (!m.mode && !m.speed_deg_s) {
        std::cerr << "r2dctl mode: give a mode, --speed or both\n";
        return Exit::usage;
    }
    return simple(o, m);
}

int run_record(const Options& o, const Commands& c) {
    if (c.rec.sweeps == 0 && c.rec.scans == 0 && c.rec.seconds <= 0) {
        std::cerr << "r2dctl record: give --sweeps, --scans or --seconds\n";
        return Exit::usage;
    }
    const auto set = parse_fields(c.record_fields);
    if (!set) return Exit::usage;
    return record(o, c.rec, *set);
}

/// Runs the subcommand the command line named; the exit code.
int dispatch(const Options& o, Commands& c) {
    if (*c.status) return simple(o, rc::StatusRequest{});
    if (*c.devices) return simple(o, rc::DevicesRequest{});
    if (*c.config) return simple(o, rc::ConfigRequest{});
    if (*c.watch) return run_watch(o, c);
    if (*c.mode) return run_mode(o, c);
    if (*c.calibrate) {
        rc::CalibrateRequest r;
        r.action = c.query ? rc::CalibrateAction::query : c.cancel ? rc::CalibrateAction::cancel : rc::CalibrateAction::start;
        r.sweeps = c.sweeps;
        return calibrate(o, r, c.wait, c.summary, c.truth_path);
    }
    if (*c.ptu_goto) {
        if (!c.go.pan_deg && !c.go.tilt_deg) {
            std::cerr << "r2dctl ptu goto: give --pan, --tilt or both\n";
            return Exit::usage;
        }
        return simple(o, c.go);
    }
    if (*c.ptu_halt) return simple(o, rc::PtuRequest{rc::PtuAction::halt, {}, {}, {}});
    if (*c.record) return run_record(o, c);
    return Exit::usage;
}

/// The exit code for a client failure.
int exit_code_of(const rc::ClientError& e) {
    switch (e.kind()) {
    case rc::ClientError::Kind::connect:
    case rc::ClientError::Kind::io:
    case rc::ClientError::Kind::closed: return Exit::connection;
    case rc::ClientError::Kind::timeout:
    case rc::ClientError::Kind::protocol: return Exit::protocol;
    }
    return Exit::usage;
}

}  // namespace

int main(int argc, char** argv) {
    std::signal(SIGPIPE, SIG_IGN);  // a closed stdout is an error return, not a death
    r2d::cli::App app("r2dctl: control r2dlidard and read its stream (docs/protocol.md)");
    app.require_subcommand(1);
    Options o;
    app.add_option("--socket", o.socket_path, "the daemon's unix socket")->capture_default_str();
    app.add_option("--tcp", o.tcp, "connect over TCP instead (HOST:PORT)");
    app.add_option("--timeout", o.timeout_s, "seconds to wait for an answer")->check(r2d::cli::positive())->capture_default_str();
    app.add_flag("--compact", o.compact, "print JSON on one line");

    Commands c;
    c.status = app.add_subcommand("status", "the daemon's status");
    c.devices = app.add_subcommand("devices", "the LIDAR and the PTU: model, firmware, state, rates, errors");
    c.config = app.add_subcommand("config", "the effective configuration");
    add_watch(app, c);
    add_mode(app, c);
    add_calibrate(app, c);
    add_ptu(app, c);
    add_record(app, c);

    if (const auto exit_code = app.parse(argc, argv)) return *exit_code == 0 ? Exit::ok : Exit::usage;
    if (!o.tcp.empty()) {
        auto endpoint = r2d::text::parse_host_port(o.tcp);
        if (!endpoint) {
            std::cerr << "r2dctl: --tcp: " << endpoint.error().message << '\n';
            return Exit::usage;
        }
        o.tcp_endpoint = *endpoint;
    }
    try {
        return dispatch(o, c);
    } catch (const rc::ClientError& e) {
        std::cerr << "r2dctl: " << e.what() << '\n';
        return exit_code_of(e);
    }
}
