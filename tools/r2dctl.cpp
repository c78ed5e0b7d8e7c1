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
//                                          N 360° sweeps (both halves, from the next front
//                                          half), N scans or S seconds of scans, into one PLY
//                                          or PCD v0.7 file (binary unless --ascii)
//
// Exit codes: 0 done; 1 the daemon refused (its ERROR on stderr) or a calibration failed;
// 2 bad usage; 3 cannot connect, or the connection broke; 4 no answer in time or a reply that is
// not the protocol.
#include "r2d/client/cloud_files.hpp"
#include "r2d/client/connection.hpp"

#include <CLI/CLI.hpp>

#include <unistd.h>

#include <algorithm>
#include <csignal>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <optional>
#include <string>

namespace rc = r2d::client;

namespace {

enum Exit : int { ok = 0, refused = 1, usage = 2, connection = 3, protocol = 4 };

struct Options {
    std::string socket_path{rc::default_socket_path};
    std::string tcp;
    double timeout_s = 5.0;
    bool compact = false;
};

[[nodiscard]] std::chrono::milliseconds timeout_of(const Options& o) {
    return std::chrono::milliseconds(static_cast<long long>(o.timeout_s * 1000.0));
}

rc::Connection connect(const Options& o) {
    if (o.tcp.empty()) return rc::Connection::connect_unix(o.socket_path, timeout_of(o));
    const auto colon = o.tcp.rfind(':');
    if (colon == std::string::npos || colon + 1 == o.tcp.size()) throw CLI::ValidationError("--tcp", "expects HOST:PORT");
    int port = 0;
    try {
        port = std::stoi(o.tcp.substr(colon + 1));
    } catch (const std::exception&) {
        port = -1;
    }
    if (port <= 0 || port > 65535) throw CLI::ValidationError("--tcp", "the port must be 1..65535");
    return rc::Connection::connect_tcp(o.tcp.substr(0, colon), static_cast<std::uint16_t>(port), timeout_of(o));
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
        std::ifstream in(truth_path);
        nlohmann::json t = nlohmann::json::parse(in, nullptr, false);
        if (!in.good() && !in.eof()) {
            std::cerr << "r2dctl: cannot read " << truth_path << '\n';
            return Exit::usage;
        }
        if (t.is_discarded() || !t.is_object() || !t.contains("installation")) {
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
};

int record(const Options& o, const RecordOptions& r, rc::FieldSet fields) {
    const bool ply = r.output.size() > 4 && r.output.ends_with(".ply");
    const bool pcd = r.output.size() > 4 && r.output.ends_with(".pcd");
    if (!ply && !pcd) {
        std::cerr << "r2dctl record: the output must end in .ply or .pcd\n";
        return Exit::usage;
    }
    rc::Connection c = connect(o);
    rc::WatchRequest w;
    w.sweeps = r.sweeps > 0;
    w.scans = !w.sweeps;
    w.fields = fields;
    const rc::Message answer = c.request(w, timeout_of(o));
    if (answer.cls == "ERROR") return refused_by_daemon(answer);

    std::vector<rc::Point> points;
    std::uint64_t clouds = 0;
    std::uint64_t incomplete = 0;
    const std::uint64_t halves_wanted = 2 * r.sweeps;
    std::vector<rc::Point> pending;  // the front half of the sweep being recorded
    bool have_front = false;
    std::uint64_t front_sweep = 0;
    const auto end = std::chrono::steady_clock::now() + std::chrono::duration_cast<std::chrono::steady_clock::duration>(std::chrono::duration<double>(r.seconds));
    for (;;) {
        if (r.seconds > 0) {
            const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(end - std::chrono::steady_clock::now());
            if (left.count() <= 0) break;
            rc::Message m;
            try {
                m = c.read(left);
            } catch (const rc::ClientError& e) {
                if (e.kind() != rc::ClientError::Kind::timeout) throw;
                break;
            }
            if (m.cls == "DROPPED") std::cerr << "r2dctl record: " << m.json.value("frames", 0) << " frames dropped (reading too slowly)\n";
            if (!m.cloud) continue;
            const auto pts = m.cloud->points();
            points.insert(points.end(), pts.begin(), pts.end());
            ++clouds;
            continue;
        }
        const rc::Message m = c.read();
        if (m.cls == "DROPPED") {
            std::cerr << "r2dctl record: " << m.json.value("frames", 0) << " frames dropped (reading too slowly)\n";
            pending.clear();  // a sweep with a dropped half is not whole
            have_front = false;
        }
        if (!m.cloud) continue;
        if (halves_wanted == 0) {
            const auto pts = m.cloud->points();
            points.insert(points.end(), pts.begin(), pts.end());
            if (++clouds >= r.scans) break;
            continue;
        }
        // Whole sweeps only: a complete front half, then the complete followed half of the same
        // sweep. A half the daemon marked incomplete (a fault, a mode or tilt change) makes its
        // sweep unusable: it is skipped and counted, and the next front half starts over.
        const rc::CloudHeader& h = m.cloud->header;
        if (h.half == rc::SweepHalf::front) {
            pending.clear();
            have_front = h.complete;
            if (!h.complete) ++incomplete;
            if (!have_front) continue;
            front_sweep = h.sweep_id;
            pending = m.cloud->points();
            continue;
        }
        if (!have_front || h.sweep_id != front_sweep) continue;  // the followed half of a sweep under way
        have_front = false;
        if (!h.complete) {
            ++incomplete;
            pending.clear();
            continue;
        }
        const auto pts = m.cloud->points();
        points.insert(points.end(), pending.begin(), pending.end());
        points.insert(points.end(), pts.begin(), pts.end());
        pending.clear();
        clouds += 2;
        if (clouds >= halves_wanted) break;
    }
    std::ofstream out(r.output, std::ios::binary | std::ios::trunc);
    if (!out || !rc::write_cloud_file(out, ply ? rc::CloudFileFormat::ply : rc::CloudFileFormat::pcd, !r.ascii, points, fields)) {
        std::cerr << "r2dctl record: cannot write " << r.output << '\n';
        return Exit::refused;
    }
    std::cerr << "r2dctl record: " << points.size() << " points from " << clouds << (halves_wanted > 0 ? " half sweeps" : " scans") << " to "
              << r.output << '\n';
    if (incomplete > 0)
        std::cerr << "r2dctl record: " << incomplete << (halves_wanted > 0 ? " half sweep(s)" : " cloud(s)")
                  << " marked incomplete by the daemon skipped\n";
    return Exit::ok;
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

}  // namespace

int main(int argc, char** argv) {
    std::signal(SIGPIPE, SIG_IGN);  // a closed stdout is an error return, not a death
    CLI::App app("r2dctl: control r2dlidard and read its stream (docs/protocol.md)");
    app.require_subcommand(1);
    Options o;
    app.add_option("--socket", o.socket_path, "the daemon's unix socket")->capture_default_str();
    app.add_option("--tcp", o.tcp, "connect over TCP instead (HOST:PORT)");
    app.add_option("--timeout", o.timeout_s, "seconds to wait for an answer")->check(CLI::PositiveNumber)->capture_default_str();
    app.add_flag("--compact", o.compact, "print JSON on one line");

    auto* status = app.add_subcommand("status", "the daemon's status");
    auto* devices = app.add_subcommand("devices", "the LIDAR and the PTU: model, firmware, state, rates, errors");
    auto* config = app.add_subcommand("config", "the effective configuration");

    auto* watch_cmd = app.add_subcommand("watch", "stream the daemon's objects as NDJSON (CLOUD headers, payloads skipped)");
    rc::WatchRequest w;
    std::vector<std::string> fields;
    std::uint64_t clouds = 0;
    watch_cmd->add_flag("--scans", w.scans, "a CLOUD per scan");
    watch_cmd->add_flag("--sweeps", w.sweeps, "a CLOUD per half sweep");
    watch_cmd->add_flag("--status", w.status, "pushed STATUS objects");
    watch_cmd->add_flag("--events", w.events, "calibration, bias and device events");
    watch_cmd->add_option("--fields", fields, "point fields (x,y,z,intensity,t,scan,beam)")->delimiter(',');
    watch_cmd->add_option("-n,--count", clouds, "stop after this many clouds (0: never)");

    auto* mode_cmd = app.add_subcommand("mode", "set the mode and/or the pan speed");
    std::string mode_name;
    std::optional<double> speed;
    mode_cmd->add_option("mode", mode_name, "idle, capture or calibrate")->check(CLI::IsMember({"idle", "capture", "calibrate"}));
    mode_cmd->add_option("--speed", speed, "continuous pan speed, deg/s");

    auto* calibrate_cmd = app.add_subcommand("calibrate", "start a calibration (or query or cancel one)");
    std::optional<int> sweeps;
    bool wait = false;
    bool query = false;
    bool cancel = false;
    calibrate_cmd->add_option("--sweeps", sweeps, "360 degree sweeps to record (1..100)");
    auto* wait_flag = calibrate_cmd->add_flag("--wait", wait, "follow the progress until the result");
    auto* query_flag = calibrate_cmd->add_flag("--query", query, "the calibration's state");
    auto* cancel_flag = calibrate_cmd->add_flag("--cancel", cancel, "cancel the running calibration");
    bool summary = false;
    std::string truth_path;
    auto* summary_flag = calibrate_cmd->add_flag("--summary", summary, "with --wait: print the result as a table");
    auto* truth_option = calibrate_cmd->add_option("--truth", truth_path,
                                                   "with --wait: a simulator's rig truth (r2dsim --rig-truth) to print beside the result");
    summary_flag->needs(wait_flag);
    truth_option->needs(wait_flag);
    query_flag->excludes(cancel_flag)->excludes(wait_flag);
    cancel_flag->excludes(wait_flag);

    auto* ptu_cmd = app.add_subcommand("ptu", "move or halt the pan-tilt unit");
    ptu_cmd->require_subcommand(1);
    auto* ptu_goto = ptu_cmd->add_subcommand("goto", "go to a pan and/or tilt angle");
    rc::PtuRequest go;
    go.action = rc::PtuAction::go_to;
    ptu_goto->add_option("--pan", go.pan_deg, "pan, degrees");
    ptu_goto->add_option("--tilt", go.tilt_deg, "tilt, degrees");
    ptu_goto->add_option("--speed", go.speed_deg_s, "slew speed, deg/s");
    auto* ptu_halt = ptu_cmd->add_subcommand("halt", "stop both axes");

    auto* record_cmd = app.add_subcommand("record", "record sweeps or scans to a PLY or PCD file");
    RecordOptions rec;
    std::vector<std::string> record_fields;
    auto* rec_sweeps = record_cmd->add_option("--sweeps", rec.sweeps, "360 degree sweeps (both halves)")->check(CLI::PositiveNumber);
    auto* rec_scans = record_cmd->add_option("--scans", rec.scans, "scans")->check(CLI::PositiveNumber);
    auto* rec_seconds = record_cmd->add_option("--seconds", rec.seconds, "seconds of scans")->check(CLI::PositiveNumber);
    rec_sweeps->excludes(rec_scans)->excludes(rec_seconds);
    rec_scans->excludes(rec_seconds);
    record_cmd->add_option("-o,--output", rec.output, "FILE.ply or FILE.pcd")->required();
    record_cmd->add_flag("--ascii", rec.ascii, "ASCII instead of binary");
    record_cmd->add_option("--fields", record_fields, "point fields (default all)")->delimiter(',');

    try {
        app.parse(argc, argv);
    } catch (const CLI::ParseError& e) {
        return app.exit(e) == 0 ? Exit::ok : Exit::usage;
    }

    try {
        if (*status) return simple(o, rc::StatusRequest{});
        if (*devices) return simple(o, rc::DevicesRequest{});
        if (*config) return simple(o, rc::ConfigRequest{});
        if (*watch_cmd) {
            const auto set = parse_fields(fields);
            if (!set) return Exit::usage;
            w.fields = *set;
            if (!w.scans && !w.sweeps && !w.status && !w.events) {
                std::cerr << "r2dctl watch: name at least one of --scans, --sweeps, --status, --events\n";
                return Exit::usage;
            }
            return watch(o, w, clouds);
        }
        if (*mode_cmd) {
            rc::ModeRequest m;
            if (!mode_name.empty()) m.mode = mode_name == "idle" ? rc::Mode::idle : mode_name == "capture" ? rc::Mode::capture : rc::Mode::calibrate;
            m.speed_deg_s = speed;
            if (!m.mode && !m.speed_deg_s) {
                std::cerr << "r2dctl mode: give a mode, --speed or both\n";
                return Exit::usage;
            }
            return simple(o, m);
        }
        if (*calibrate_cmd) {
            rc::CalibrateRequest r;
            r.action = query ? rc::CalibrateAction::query : cancel ? rc::CalibrateAction::cancel : rc::CalibrateAction::start;
            r.sweeps = sweeps;
            return calibrate(o, r, wait, summary, truth_path);
        }
        if (*ptu_goto) {
            if (!go.pan_deg && !go.tilt_deg) {
                std::cerr << "r2dctl ptu goto: give --pan, --tilt or both\n";
                return Exit::usage;
            }
            return simple(o, go);
        }
        if (*ptu_halt) return simple(o, rc::PtuRequest{rc::PtuAction::halt, {}, {}, {}});
        if (*record_cmd) {
            if (rec.sweeps == 0 && rec.scans == 0 && rec.seconds <= 0) {
                std::cerr << "r2dctl record: give --sweeps, --scans or --seconds\n";
                return Exit::usage;
            }
            const auto set = parse_fields(record_fields);
            if (!set) return Exit::usage;
            return record(o, rec, *set);
        }
    } catch (const CLI::ValidationError& e) {
        std::cerr << "r2dctl: " << e.what() << '\n';
        return Exit::usage;
    } catch (const rc::ClientError& e) {
        std::cerr << "r2dctl: " << e.what() << '\n';
        switch (e.kind()) {
        case rc::ClientError::Kind::connect:
        case rc::ClientError::Kind::io:
        case rc::ClientError::Kind::closed: return Exit::connection;
        case rc::ClientError::Kind::timeout:
        case rc::ClientError::Kind::protocol: return Exit::protocol;
        }
    }
    return Exit::usage;
}
