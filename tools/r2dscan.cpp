// r2dscan: stream a UTM-30LX (real, simulated or recorded) through the driver and print one line
// per second: scan rate, sensor stamp, host time of step 0, clock offset, a few ranges, counters.
// With --decode, decode any recorded stream of device bytes instead (r2dscan_decode.hpp).
#include "r2dscan_decode.hpp"

#include "r2d/common/log.hpp"
#include "r2d/common/text.hpp"
#include "r2d/transport/bytelog.hpp"
#include "r2d/transport/recorder.hpp"
#include "r2d/transport/replay.hpp"
#include "r2d/transport/serial.hpp"
#include "r2d/transport/tcp.hpp"
#include "r2d/utm30lx/driver.hpp"

#include "r2d/common/cli.hpp"
#include <boost/asio/io_context.hpp>
#include <boost/asio/signal_set.hpp>
#include <boost/asio/steady_timer.hpp>

#include <cinttypes>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <functional>
#include <memory>
#include <optional>
#include <string>

namespace asio = boost::asio;
using namespace r2d;

namespace {

struct Options {
    std::string device;
    std::string tcp;
    std::string replay;
    std::string decode;
    std::string format = "auto";
    bool quiet = false;
    std::string record;
    double seconds = 0;
    bool intensity = false;
    std::string log_level = "info";
    std::string pacing = "recorded";
    double connect_timeout_s = 10;
    double clock_period_s = 60;
    int stream_timeout_ms = 250;
    int cluster = 1;
    /// Given on the command line: a replay's recorded value does not override it.
    bool intensity_given = false, clock_period_given = false, cluster_given = false;
};

std::string range_text(const utm30lx::Scan& s, int step) {
    if (step < s.start_step || step > s.end_step) return "-";
    const std::size_t i = static_cast<std::size_t>((step - s.start_step) / s.cluster);
    if (i >= s.ranges_mm.size()) return "-";
    const std::uint32_t mm = s.ranges_mm[i];
    const std::uint32_t dmin = s.geometry ? static_cast<std::uint32_t>(s.geometry->pp().dmin_mm) : 23;
    if (mm < dmin) return "err" + std::to_string(mm);
    char buf[32];
    std::snprintf(buf, sizeof buf, "%.3fm", mm / 1000.0);
    return buf;
}

/// Reads the command line into `o`; an exit code when the program should end (help, usage).
std::optional<int> parse_command_line(int argc, char** argv, Options& o) {
    r2d::cli::App app{"Stream UTM-30LX scans through the r2dlidar driver and print one line per second."};
    auto* dev = app.add_option("--device", o.device, "serial device or pty, e.g. /dev/ttyACM0");
    auto* tcp = app.add_option("--tcp", o.tcp, "HOST:PORT of an Ethernet unit or the simulator");
    auto* rep = app.add_option("--replay", o.replay, "byte log recorded with --record")->check(r2d::cli::existing_file());
    auto* dec = app.add_option("--decode", o.decode,
                               "decode the bytes a device sent, recorded by any program (byte log or raw capture), "
                               "and print every reply, scan and error; no driver, nothing is written");
    dev->excludes(tcp)->excludes(rep)->excludes(dec);
    tcp->excludes(dev)->excludes(rep)->excludes(dec);
    rep->excludes(dev)->excludes(tcp)->excludes(dec);
    app.add_option("--format", o.format, "--decode input: auto (a byte log when it starts with its magic, else raw), "
                                         "bytelog, or raw")
        ->check(r2d::cli::one_of({"auto", "bytelog", "raw"}));
    app.add_flag("--quiet", o.quiet, "--decode: print only errors and the summary");
    auto* rec = app.add_option("--record", o.record, "write every byte exchanged to this byte log (docs/bytelog.md)");
    dec->excludes(rec);
    app.add_option("--seconds", o.seconds, "stop after this many seconds (0: until SIGINT/SIGTERM)")
        ->check(r2d::cli::non_negative());
    auto* intensity = app.add_flag("--intensity", o.intensity, "stream ME (ranges + intensities) instead of MD");
    app.add_option("--log-level", o.log_level, "trace, debug, info, warn, error, critical, off");
    app.add_option("--pacing", o.pacing, "replay speed: recorded or fast")->check(r2d::cli::one_of({"recorded", "fast"}));
    app.add_option("--connect-timeout", o.connect_timeout_s,
                   "fail when no scan stream is established within this many seconds")
        ->check(r2d::cli::positive());
    auto* clock_period = app.add_option("--clock-period", o.clock_period_s, "clock re-estimation period in s (0: never)")
        ->check(r2d::cli::non_negative());
    app.add_option("--stream-timeout-ms", o.stream_timeout_ms, "no data for this long is a device loss")
        ->check(r2d::cli::range(20, 60000));
    auto* cluster = app.add_option("--cluster", o.cluster, "steps merged per value")->check(r2d::cli::range(1, 99));
    if (const auto exit_code = app.parse(argc, argv)) return *exit_code == 0 ? 0 : 2;  // --help is 0; every usage error is 2
    o.intensity_given = intensity->count() > 0;
    o.clock_period_given = clock_period->count() > 0;
    o.cluster_given = cluster->count() > 0;
    return std::nullopt;
}

/// The header note that carries the driver's options (docs/bytelog.md).
constexpr std::string_view kDriverNote = "driver";

/// A replay reproduces the recorded conversation only when the driver asks the same questions
/// at the same moments, so the options that shape the conversation travel in the log header
/// ("driver scan=ME cluster=1 clock_period_ms=60000") and are applied unless given explicitly.
/// An exit code when the log cannot be read.
std::optional<int> adopt_recorded_options(Options& o) {
    transport::ByteLogReader header;
    if (auto opened = header.open(o.replay); !opened) {
        std::fprintf(stderr, "r2dscan: --replay: %s\n", opened.error().message.c_str());
        return 1;
    }
    for (const auto& [k, v] : transport::parse_byte_log_note(header.description(), kDriverNote)) {
        try {
            if (k == "scan" && !o.intensity_given) o.intensity = v == "ME";
            else if (k == "cluster" && !o.cluster_given) o.cluster = std::stoi(v);
            else if (k == "clock_period_ms" && !o.clock_period_given) o.clock_period_s = std::stod(v) / 1000.0;
        } catch (const std::exception&) {
            std::fprintf(stderr, "r2dscan: --replay: ignoring the malformed recorded option \"%s=%s\"\n", k.c_str(), v.c_str());
        }
    }
    return std::nullopt;
}

/// The byte source the options name, wrapped in a recorder with --record; null (and
/// `exit_code` set) when it cannot be made.
std::unique_ptr<transport::Transport> make_transport(asio::io_context& io, const Options& o, int& exit_code) {
    std::unique_ptr<transport::Transport> tr;
    if (!o.device.empty()) {
        tr = std::make_unique<transport::SerialTransport>(io, o.device);
    } else if (!o.tcp.empty()) {
        const auto endpoint = text::parse_host_port(o.tcp);
        if (!endpoint) {
            std::fprintf(stderr, "r2dscan: --tcp: \"%s\" is not HOST:PORT: %s\n", o.tcp.c_str(),
                         endpoint.error().message.c_str());
            exit_code = 2;
            return nullptr;
        }
        tr = std::make_unique<transport::TcpTransport>(io, endpoint->host, std::to_string(endpoint->port));
    } else {
        tr = std::make_unique<transport::ReplayTransport>(
            io, o.replay, o.pacing == "fast" ? transport::ReplayPacing::fast : transport::ReplayPacing::recorded);
    }
    if (o.record.empty()) return tr;
    const std::string note = transport::format_byte_log_note(
        kDriverNote, {{"scan", o.intensity ? "ME" : "MD"},
                      {"cluster", std::to_string(o.cluster)},
                      {"clock_period_ms", std::to_string(static_cast<std::int64_t>(o.clock_period_s * 1000))}});
    auto rec = std::make_unique<transport::Recorder>(std::move(tr), o.record, note);
    if (!rec->log_ok()) {
        std::fprintf(stderr, "r2dscan: --record: %s\n", rec->log_error().c_str());
        exit_code = 1;
        return nullptr;
    }
    return rec;
}

/// The line printed every second.
std::string second_line(int second, const utm30lx::Status& st, const std::optional<utm30lx::Scan>& last, std::uint64_t rate) {
    char line[512];
    if (!last) {
        std::snprintf(line, sizeof line, "t=%ds %s no scans yet%s%s", second, std::string(utm30lx::to_string(st.state)).c_str(),
                      st.last_error.empty() ? "" : ": ", st.last_error.c_str());
        return line;
    }
    const auto& c = st.counters;
    const double offset_s = static_cast<double>(st.clock_offset_ns) / 1e9;
    const std::string drift = st.drift_ppm ? std::to_string(static_cast<int>(std::lround(*st.drift_ppm))) + "ppm" : "n/a";
    std::snprintf(line, sizeof line,
                  "t=%ds %s rate=%" PRIu64 "/s stamp=%" PRIu64 "ms step0=%.6fs offset=%+.6fs "
                  "spread=%.2fms drift=%s r180=%s r540=%s r900=%s ok=%" PRIu64 " cks=%" PRIu64 " mal=%" PRIu64 " trunc=%" PRIu64
                  " garb=%" PRIu64 " hw=%" PRIu64 " stuck=%" PRIu64 " miss=%" PRIu64 " to=%" PRIu64 " lost=%" PRIu64 " rc=%" PRIu64,
                  second, std::string(utm30lx::to_string(st.state)).c_str(), rate, last->sensor_stamp_ms,
                  static_cast<double>(last->host_step0_ns) / 1e9, offset_s, static_cast<double>(st.clock_spread_ns) / 1e6,
                  drift.c_str(), range_text(*last, 180).c_str(), range_text(*last, 540).c_str(), range_text(*last, 900).c_str(),
                  c.scans_ok, c.dropped_checksum, c.dropped_malformed, c.dropped_truncated, c.garbage_errors, c.hw_fault_blocks,
                  c.stuck_stamps, c.missed_scans, c.timeouts, c.connection_losses, c.reconnects);
    return line;
}

void print_summary(const utm30lx::Status& st, const std::string& reason) {
    const auto& c = st.counters;
    std::printf("summary: %s; scans=%" PRIu64 " checksum=%" PRIu64 " malformed=%" PRIu64 " truncated=%" PRIu64 " garbage=%" PRIu64
                " hw_fault_blocks=%" PRIu64 " missed=%" PRIu64 " timeouts=%" PRIu64 " losses=%" PRIu64 " reconnects=%" PRIu64
                " clock_bursts=%" PRIu64 " clock_rejected=%" PRIu64 " offset=%+.6fs spread=%.3fms\n",
                reason.c_str(), c.scans_ok, c.dropped_checksum, c.dropped_malformed, c.dropped_truncated, c.garbage_errors,
                c.hw_fault_blocks, c.missed_scans, c.timeouts, c.connection_losses, c.reconnects, c.clock_bursts,
                c.clock_bursts_rejected,
                static_cast<double>(st.clock_offset_ns) / 1e9, static_cast<double>(st.clock_spread_ns) / 1e6);
}

/// The driver's options from the command line.
utm30lx::DriverOptions driver_options(const Options& o) {
    utm30lx::DriverOptions dopt;
    dopt.scan_command = o.intensity ? scip::Command::me : scip::Command::md;
    dopt.cluster = static_cast<std::uint8_t>(o.cluster);
    dopt.clock_period = std::chrono::milliseconds(static_cast<std::int64_t>(o.clock_period_s * 1000));
    dopt.stream_timeout = std::chrono::milliseconds(o.stream_timeout_ms);
    if (!o.replay.empty()) dopt.reconnect = false;  // a replay ends; nothing to reconnect to
    return dopt;
}

/// Runs the driver over `tr` until the options' end, a signal or the driver's own stop; prints a
/// line per second and the summary; returns the exit code.
int stream(asio::io_context& io, const Options& o, std::unique_ptr<transport::Transport> tr) {
    std::optional<utm30lx::Scan> last;
    std::uint64_t scans_in_period = 0;
    bool ever_streamed = false;
    utm30lx::Utm30lxDriver driver(
        io, std::move(tr), driver_options(o),
        [&](const utm30lx::Scan& s) {
            last = s;
            ++scans_in_period;
        },
        [&](utm30lx::State s, const std::string&) {
            if (s == utm30lx::State::streaming) ever_streamed = true;
            if (s == utm30lx::State::stopped) io.stop();
        });

    int exit_code = 0;
    std::string exit_reason;
    asio::signal_set signals(io, SIGINT, SIGTERM);
    signals.async_wait([&](const boost::system::error_code& ec, int sig) {
        if (ec) return;
        exit_reason = std::string("signal ") + (sig == SIGINT ? "SIGINT" : "SIGTERM");
        io.stop();
    });

    const auto t0 = std::chrono::steady_clock::now();
    asio::steady_timer tick(io);
    int second = 0;
    std::function<void()> arm;
    arm = [&] {
        tick.expires_at(t0 + std::chrono::seconds(second + 1));
        tick.async_wait([&](const boost::system::error_code& ec) {
            if (ec) return;
            ++second;
            const auto st = driver.status();
            std::printf("%s\n", second_line(second, st, last, scans_in_period).c_str());
            std::fflush(stdout);
            scans_in_period = 0;
            if (!ever_streamed && second >= o.connect_timeout_s) {
                exit_code = 1;
                exit_reason = "no scan stream within " + std::to_string(static_cast<int>(o.connect_timeout_s)) + " s" +
                              (st.last_error.empty() ? "" : " (last error: " + st.last_error + ")");
                io.stop();
            } else if (o.seconds > 0 && second >= o.seconds) {
                exit_reason = "done after " + std::to_string(second) + " s";
                io.stop();
            } else {
                arm();
            }
        });
    };
    arm();

    driver.start();
    io.run();

    const auto st = driver.status();
    if (exit_reason.empty()) {
        // The driver stopped by itself: a replay ended, or the options were refused.
        if (st.state == utm30lx::State::stopped && ever_streamed && !o.replay.empty()) {
            exit_reason = "replay finished";
        } else {
            exit_code = 1;
            exit_reason = st.last_error.empty() ? "driver stopped" : st.last_error;
        }
    }
    // Leave the sensor idle: QT goes out, then the transport closes.
    driver.stop();
    io.restart();
    io.run_for(std::chrono::milliseconds(200));

    print_summary(st, exit_reason);
    if (exit_code != 0) std::fprintf(stderr, "r2dscan: %s\n", exit_reason.c_str());
    return exit_code;
}

}  // namespace

int main(int argc, char** argv) {
    Options o;
    if (const auto exit_code = parse_command_line(argc, argv, o)) return *exit_code;

    if (!o.decode.empty()) {
        tools::DecodeOptions d;
        d.path = o.decode;
        d.format = o.format == "raw" ? tools::DecodeFormat::raw
                   : o.format == "bytelog" ? tools::DecodeFormat::bytelog
                                           : tools::DecodeFormat::detect;
        d.quiet = o.quiet;
        return tools::decode_recording(d, stdout, stderr);
    }
    if (o.device.empty() && o.tcp.empty() && o.replay.empty()) {
        std::fprintf(stderr, "r2dscan: one of --device, --tcp, --replay or --decode is required (see --help)\n");
        return 2;
    }
    r2d::log::Level level{};
    if (!r2d::log::parse_level(o.log_level, level)) {
        std::fprintf(stderr, "r2dscan: --log-level: unknown level \"%s\"\n", o.log_level.c_str());
        return 2;
    }
    r2d::log::set_level(level);
    if (!o.replay.empty()) {
        if (const auto exit_code = adopt_recorded_options(o)) return *exit_code;
    }
    asio::io_context io;
    int exit_code = 0;
    auto tr = make_transport(io, o, exit_code);
    if (!tr) return exit_code;
    return stream(io, o, std::move(tr));
}
