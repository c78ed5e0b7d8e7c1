// Interoperability: MRPT's CHokuyoURG, an SCIP 2.0 client written independently of this project,
// reads scans from the real r2dsim program over a pty and over TCP, in distance (MD) and
// intensity (ME) mode. Every observation MRPT reports is matched, value by value, against the
// scan the simulator says it sent (its --scan-truth file).
//
// What MRPT 2.5.8 does, read from its binary and confirmed by these tests:
// - serial: QT, QT, SS115200, SCIP2.0, SCIP2.0, BM, HS0, PP, VV, MD; TCP: the same without SS and
//   with one SCIP2.0. The whole start runs twice, and turnOff() plus the destructor send QT, QT.
//   Intensity mode sends ME instead of MD on serial and TCP alike: MRPT chooses between them from
//   setIntensityMode() alone;
// - the scan request is "M{D|E}{first}{last}01{interval}00" with first/last from PP AMIN/AMAX;
// - range = float(value) * 0.001f, valid iff value >= 20 and range <= DMAX/1000: error codes
//   1..19 are invalid, but 20..22 (below DMIN 23) are reported valid;
// - aperture = N * 2*pi / ARES for N rays, i.e. 270.25 deg for steps 0..1080, and rays spread
//   over it evenly: each ray's angle is off the true step angle by up to half a step (0.125 deg,
//   at the ends); rightToLeft = true;
// - no checksum is verified (the last character of each line is dropped), hence the byte tap
//   between MRPT and the simulator in the TCP tests (a pty cannot be tapped; over the pty only
//   the truth file's "corrupted" flag would show a bad checksum);
// - from the 11th observation on, stamps follow the sensor timer: stamp = t0 + (timer - timer0) ms,
//   in unsigned 32-bit arithmetic with no 2^24 wrap handling;
// - a block that never ends with an empty line (e.g. CR LF endings) keeps doProcessSimple() from
//   returning while data flows, and once the sensor is gone switchLaserOff() reconnects and
//   recurses until the stack overflows: hence the watchdog and the abandon path of run_mrpt().

#include "mrpt_session.hpp"
#include "scip_wire.hpp"
#include "tcp_tap.hpp"
#include "temp_dir.hpp"

#include "support/scan_truth.hpp"
#include "support/sim_process.hpp"

#include <catch2/catch.hpp>

#include <signal.h>
#include <stdlib.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cfloat>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <map>
#include <sstream>
#include <thread>

#ifndef R2DSIM_PATH
#error "R2DSIM_PATH must name the r2dsim executable"
#endif
#ifndef R2D_SIM_CONFIG
#error "R2D_SIM_CONFIG must name the simulator scene"
#endif

namespace {

using r2d::interop::MrptRun;
using r2d::interop::ObservedScan;
using r2d::interop::TempDir;
using r2d::test_support::TruthScan;

constexpr std::size_t kWantedScans = 40;
constexpr auto kMrptBudget = std::chrono::seconds(60);
constexpr auto kWatchdogSlack = std::chrono::seconds(30);
constexpr auto kSimReadyTimeout = std::chrono::milliseconds(15000);

// UTM-30LX geometry (PP of the capture; the default scene emulates this unit).
constexpr int kFirstStep = 0;
constexpr int kLastStep = 1080;
constexpr int kFrontStep = 540;
constexpr int kStepsPerTurn = 1440;
constexpr float kMaxRangeM = 60.0F;
constexpr int kMrptMinValidValue = 20;  // MRPT's threshold; the sensor's DMIN is 23
constexpr int kSensorMinValidValue = 23;
// MRPT copies the sensor timer into stamps only after ten observations (its sync delay).
constexpr std::size_t kFirstSyncedObservation = 12;

const double kStepRad = 2.0 * M_PI / kStepsPerTurn;

// The black cabinet of utm30lx-room-black-cabinet.toml: sensor at x 0.4, z 1.0, scanning the x-z
// plane with positive angles up; the cabinet's front face is at x 1.5 from z 0 to z 1.6. Its
// beams return error code 1 over this arc, which is not symmetric about the front, so a reversed
// step direction would show.
const double kCabinetLowRad = std::atan2(0.0 - 1.0, 1.5 - 0.4);   // -42.27 deg
const double kCabinetHighRad = std::atan2(1.6 - 1.0, 1.5 - 0.4);  // +28.61 deg
// Step quantisation (0.25 deg) plus MRPT's ray-angle offset (up to 0.125 deg), with room to spare.
const double kArcMarginRad = 0.5 * M_PI / 180.0;

/// A thread that is joined when it goes out of scope, so that a failing check cannot leave it
/// running (std::thread would call std::terminate).
class JoiningThread {
public:
    template <typename F>
    explicit JoiningThread(F&& body) : thread_(std::forward<F>(body)) {}
    ~JoiningThread() { join(); }
    JoiningThread(const JoiningThread&) = delete;
    JoiningThread& operator=(const JoiningThread&) = delete;
    void join() {
        if (thread_.joinable()) thread_.join();
    }

private:
    std::thread thread_;
};

std::string join(const std::vector<std::string>& items, const std::string& separator) {
    std::string out;
    for (std::size_t i = 0; i < items.size(); ++i) out += (i ? separator : "") + items[i];
    return out;
}

/// The last MRPT log messages, each cut to one printable line, for failure messages. The
/// "parseResponse(): RX" messages (whole frames) are left out.
std::string last_log_lines(const MrptRun& run, std::size_t count) {
    std::vector<std::string> lines;
    for (auto it = run.log.rbegin(); it != run.log.rend() && lines.size() < count; ++it) {
        if (it->text.find("parseResponse(): RX") != std::string::npos) continue;
        lines.push_back(it->level + ": " + r2d::interop::printable(it->text, 160));
    }
    std::reverse(lines.begin(), lines.end());
    return join(lines, "\n");
}

std::vector<std::int64_t> mrpt_values_mm(const ObservedScan& scan) {
    std::vector<std::int64_t> values;
    values.reserve(scan.range_m.size());
    for (const float range : scan.range_m) values.push_back(std::llround(double(range) * 1000.0));
    return values;
}

/// Explains why an MRPT scan matches no truth scan: the truth scan and step shift (-1, 0, +1)
/// that agree best, where they differ, and the scale between the two (a unit error shows as 10).
std::string explain_unmatched(const std::vector<std::int64_t>& seen,
                              const std::vector<TruthScan>& truth) {
    std::ostringstream out;
    out << "MRPT scan with " << seen.size() << " values matches no truth scan.";
    std::size_t best = truth.size();
    int best_shift = 0;
    std::size_t best_equal = 0;
    for (std::size_t t = 0; t < truth.size(); ++t) {
        const auto& sent = truth[t].ranges_mm;
        for (const int shift : {0, -1, 1}) {
            std::size_t equal = 0;
            for (std::size_t i = 1; i + 1 < std::min(sent.size(), seen.size()); ++i) {
                equal += seen[i] == sent[static_cast<std::size_t>(static_cast<long>(i) + shift)];
            }
            if (best == truth.size() || equal > best_equal) {
                best = t;
                best_shift = shift;
                best_equal = equal;
            }
        }
    }
    if (best == truth.size()) return out.str() + " The truth file is empty.";
    const auto& sent = truth[best].ranges_mm;
    double seen_sum = 0.0;
    double sent_sum = 0.0;
    for (std::size_t i = 0; i < std::min(sent.size(), seen.size()); ++i) {
        seen_sum += double(seen[i]);
        sent_sum += double(sent[i]);
    }
    out << " Best agreement: truth seq " << truth[best].seq << " (" << sent.size()
        << " values) with MRPT index i = sent index i" << (best_shift >= 0 ? "+" : "") << best_shift
        << ": " << best_equal << " of " << std::min(sent.size(), seen.size()) - 2
        << " inner values equal; sent/MRPT value ratio " << (seen_sum > 0 ? sent_sum / seen_sum : 0.0)
        << "; first differences at the same index (index: MRPT vs sent):";
    int shown = 0;
    for (std::size_t i = 0; i < std::min(sent.size(), seen.size()) && shown < 6; ++i) {
        if (sent[i] != seen[i]) {
            out << ' ' << i << ": " << seen[i] << " vs " << sent[i] << ';';
            ++shown;
        }
    }
    return out.str();
}

/// What one scenario expects from MRPT and the simulator.
struct Scenario {
    bool over_tcp = false;
    bool intensity = false;
    std::string scan_command() const { return intensity ? "ME" : "MD"; }
    /// The scan request MRPT sends for the full UTM-30LX range: cluster 1, interval 0, unlimited.
    std::string scan_request() const { return scan_command() + "0000108001000"; }
};

/// Checks each MRPT observation against the truth scan with identical content.
void check_observations_against_truth(const Scenario& scenario, const MrptRun& run,
                                      const std::vector<TruthScan>& truth) {
    std::map<std::vector<std::int64_t>, std::vector<std::size_t>> truth_by_values;
    for (std::size_t t = 0; t < truth.size(); ++t) truth_by_values[truth[t].ranges_mm].push_back(t);

    std::vector<std::size_t> matched;  // truth index per observation
    std::size_t unmatched = 0;
    std::size_t error_code_values = 0;
    std::size_t below_dmin_values = 0;
    std::size_t valid_values = 0;
    double worst_angle_offset_rad = 0.0;

    for (std::size_t k = 0; k < run.scans.size(); ++k) {
        const ObservedScan& scan = run.scans[k];
        const auto seen = mrpt_values_mm(scan);
        const auto found = truth_by_values.find(seen);
        if (found == truth_by_values.end()) {
            if (++unmatched <= 3) {
                FAIL_CHECK("observation " << k << ": " << explain_unmatched(seen, truth));
            }
            continue;
        }
        // Identical scans can only come from a noise-free scene; take them in order.
        std::size_t index = found->second.front();
        for (const std::size_t candidate : found->second) {
            if (matched.empty() || candidate > matched.back()) {
                index = candidate;
                break;
            }
        }
        matched.push_back(index);
        const TruthScan& sent = truth[index];
        INFO("observation " << k << " = truth seq " << sent.seq);

        CHECK(sent.command == scenario.scan_command());
        CHECK_FALSE(sent.corrupted);
        CHECK(sent.start_step == kFirstStep);
        CHECK(sent.end_step == kLastStep);
        CHECK(sent.cluster == 1);

        // Geometry as MRPT understood it from PP.
        const std::size_t rays = static_cast<std::size_t>(kLastStep - kFirstStep + 1);
        REQUIRE(scan.range_m.size() == rays);
        REQUIRE(sent.ranges_mm.size() == rays);
        CHECK(scan.right_to_left);
        CHECK(scan.max_range_m == kMaxRangeM);
        CHECK(std::abs(double(scan.aperture_rad) - double(rays) * kStepRad) < 1e-6);
        CHECK(std::abs(scan.angle_rad[kFrontStep - kFirstStep]) < 1e-6);

        std::size_t range_mismatches = 0;
        std::size_t validity_mismatches = 0;
        std::size_t angle_problems = 0;
        std::size_t arc_problems = 0;
        std::ostringstream first_problems;
        for (std::size_t i = 0; i < rays; ++i) {
            const std::int64_t value = sent.ranges_mm[i];
            const double expected_m = double(value) / 1000.0;
            const double tolerance_m = 2.0 * FLT_EPSILON * std::max(1.0, std::abs(expected_m));
            if (std::abs(double(scan.range_m[i]) - expected_m) > tolerance_m) {
                if (range_mismatches++ < 5) {
                    first_problems << " step " << i << ": MRPT " << scan.range_m[i] << " m, sent "
                                   << value << " mm;";
                }
            }
            const bool mrpt_should_accept =
                value >= kMrptMinValidValue && float(value) * 0.001F <= kMaxRangeM;
            if (scan.valid[i] != mrpt_should_accept) {
                if (validity_mismatches++ < 5) {
                    first_problems << " step " << i << ": value " << value << " validity "
                                   << scan.valid[i] << ";";
                }
            }
            if (value < kMrptMinValidValue) ++error_code_values;
            if (value >= kMrptMinValidValue && value < kSensorMinValidValue) ++below_dmin_values;
            if (scan.valid[i]) ++valid_values;

            // Where MRPT points the ray, the scene must agree: no return exactly on the cabinet.
            const double mrpt_angle_rad = scan.angle_rad[i];
            const bool inside_arc = mrpt_angle_rad > kCabinetLowRad + kArcMarginRad &&
                                    mrpt_angle_rad < kCabinetHighRad - kArcMarginRad;
            const bool near_arc = mrpt_angle_rad > kCabinetLowRad - kArcMarginRad &&
                                  mrpt_angle_rad < kCabinetHighRad + kArcMarginRad;
            if ((inside_arc && (scan.valid[i] || value != 1)) || (!near_arc && !scan.valid[i])) {
                if (arc_problems++ < 5) {
                    first_problems << " step " << i << " at MRPT angle "
                                   << mrpt_angle_rad * 180.0 / M_PI << " deg: value " << value
                                   << ", valid " << scan.valid[i] << " (black cabinet spans "
                                   << kCabinetLowRad * 180.0 / M_PI << ".."
                                   << kCabinetHighRad * 180.0 / M_PI << " deg);";
                }
            }

            const double true_angle_rad = double(int(i) + kFirstStep - kFrontStep) * kStepRad;
            const double offset_rad = double(scan.angle_rad[i]) - true_angle_rad;
            worst_angle_offset_rad = std::max(worst_angle_offset_rad, std::abs(offset_rad));
            const bool increasing = i == 0 || scan.angle_rad[i] > scan.angle_rad[i - 1];
            if (std::abs(offset_rad) > kStepRad / 2 + 1e-5 || !increasing) {
                if (angle_problems++ < 5) {
                    first_problems << " step " << i << ": MRPT angle " << scan.angle_rad[i]
                                   << " rad, step angle " << true_angle_rad << " rad;";
                }
            }
        }
        INFO("first problems:" << first_problems.str());
        CHECK(range_mismatches == 0);
        CHECK(validity_mismatches == 0);
        CHECK(angle_problems == 0);
        CHECK(arc_problems == 0);

        if (scenario.intensity) {
            CHECK(scan.has_intensity);
            REQUIRE(sent.intensities.size() == rays);
            REQUIRE(scan.intensity.size() == rays);
            std::size_t intensity_mismatches = 0;
            std::ostringstream first_intensity_problems;
            for (std::size_t i = 0; i < rays; ++i) {
                if (scan.intensity[i] != sent.intensities[i] && intensity_mismatches++ < 5) {
                    first_intensity_problems << " step " << i << ": MRPT " << scan.intensity[i]
                                             << ", sent " << sent.intensities[i] << ';';
                }
            }
            INFO("first intensity differences:" << first_intensity_problems.str());
            CHECK(intensity_mismatches == 0);
        } else {
            CHECK_FALSE(scan.has_intensity);
            CHECK(sent.intensities.empty());
        }
    }

    // MRPT must have seen every block the simulator sent while it was reading, in order.
    INFO(unmatched << " of " << run.scans.size() << " observations match no truth scan");
    REQUIRE(unmatched == 0);
    for (std::size_t k = 1; k < matched.size(); ++k) {
        INFO("observation " << k << " is truth line " << matched[k] << ", the previous one "
                            << matched[k - 1]);
        CHECK(matched[k] == matched[k - 1] + 1);
        CHECK(truth[matched[k]].seq > truth[matched[k - 1]].seq);
    }

    // Once synchronised, MRPT's stamps advance exactly as the sensor timer the simulator sent.
    REQUIRE(run.scans.size() > kFirstSyncedObservation + 1);
    const std::size_t ref = kFirstSyncedObservation;
    std::size_t stamp_mismatches = 0;
    std::string first_stamp_mismatch;
    for (std::size_t k = ref + 1; k < run.scans.size(); ++k) {
        const std::int64_t mrpt_step_us = run.scans[k].stamp_us - run.scans[ref].stamp_us;
        const std::int64_t sent_step_us =
            (truth[matched[k]].timestamp_ms - truth[matched[ref]].timestamp_ms) * 1000;
        if (std::abs(mrpt_step_us - sent_step_us) > 1 && stamp_mismatches++ == 0) {
            first_stamp_mismatch = "observation " + std::to_string(k) + " vs " + std::to_string(ref) +
                                   ": MRPT stamps " + std::to_string(mrpt_step_us) +
                                   " us apart, sensor timer " + std::to_string(sent_step_us) + " us";
        }
    }
    INFO("first stamp mismatch: " << first_stamp_mismatch);
    CHECK(stamp_mismatches == 0);

    std::cerr << "[interop] matched " << matched.size() << " MRPT observations to truth lines "
              << (matched.empty() ? 0 : matched.front()) << ".."
              << (matched.empty() ? 0 : matched.back()) << " of " << truth.size()
              << "; values: " << valid_values << " valid, " << error_code_values
              << " error codes (< 20), " << below_dmin_values
              << " in 20..22 (valid for MRPT, below DMIN); worst MRPT ray-angle offset "
              << worst_angle_offset_rad * 180.0 / M_PI << " deg\n";
    // An error-code path that never ran would make the validity check vacuous.
    CHECK(error_code_values > 0);
}

/// Checks the bytes on the wire (TCP tap): framing and checksums, which MRPT ignores.
void check_wire(const Scenario& scenario, const MrptRun& run,
                const std::vector<r2d::interop::TappedConnection>& connections) {
    REQUIRE_FALSE(connections.empty());
    std::vector<std::string> requests;
    for (std::size_t c = 0; c < connections.size(); ++c) {
        const auto& connection = connections[c];
        INFO("TCP connection " << c << ": " << connection.to_sim.size() << " bytes to the simulator, "
                               << connection.to_client.size() << " bytes back");
        const auto problems = r2d::interop::check_reply_framing(connection.to_client);
        const std::vector<std::string> first_problems(
            problems.begin(), problems.begin() + long(std::min<std::size_t>(8, problems.size())));
        INFO("framing problems (first 8 of " << problems.size() << "):\n"
                                             << join(first_problems, "\n"));
        CHECK(problems.empty());

        const auto sent_here = r2d::interop::split_requests(connection.to_sim);
        requests.insert(requests.end(), sent_here.begin(), sent_here.end());

        std::string trailing;
        const auto blocks = r2d::interop::split_reply_blocks(connection.to_client, trailing);
        std::size_t scan_acks = 0;
        std::size_t scan_blocks = 0;
        std::ptrdiff_t last_scan_block = -1;
        std::ptrdiff_t last_qt_reply = -1;
        for (std::size_t b = 0; b < blocks.size(); ++b) {
            const auto& lines = blocks[b].lines;
            if (lines.size() < 2) continue;
            if (lines[0].rfind(scenario.scan_command(), 0) == 0) {
                INFO("scan block " << b << ": '" << r2d::interop::printable(lines[0]) << "' '"
                                   << r2d::interop::printable(lines[1]) << "'");
                // Unlimited scans: the remaining-count field of the echo stays "00".
                CHECK(lines[0] == scenario.scan_request());
                if (lines[1] == "00P") {
                    ++scan_acks;
                    CHECK(lines.size() == 2);
                } else {
                    CHECK(lines[1] == "99b");
                    ++scan_blocks;
                    // Echo, status, timestamp, then 64-character lines of the 3-character values.
                    const std::size_t value_chars =
                        std::size_t(kLastStep - kFirstStep + 1) * (scenario.intensity ? 6 : 3);
                    CHECK(lines.size() == 3 + (value_chars + 63) / 64);
                    if (lines.size() >= 3) CHECK(lines[2].size() == 5);
                    last_scan_block = static_cast<std::ptrdiff_t>(b);
                }
            }
            if (lines[0] == "QT" && lines[1] == "00P") last_qt_reply = static_cast<std::ptrdiff_t>(b);
        }
        if (scan_acks > 0) {
            // QT while streaming: the simulator finishes the block, then answers QT.
            CHECK(last_qt_reply > last_scan_block);
            CHECK(scan_blocks >= run.scans.size());
        }
        CHECK(trailing.empty());
    }
    // The tap and MRPT's own log must agree on what MRPT sent.
    CHECK(requests == run.sent_commands);
}

void run_scenario(const Scenario& scenario) {
    TempDir dir;
    const std::string truth_path = (dir.path / "truth.jsonl").string();
    std::vector<std::string> args = {"--config",      R2D_SIM_CONFIG,
                                     "--seed",        "20240613",
                                     "--scan-truth",  truth_path,
                                     "--control",     (dir.path / "control.sock").string(),
                                     "--log-level",   "info"};
    if (scenario.over_tcp) {
        args.insert(args.end(), {"--tcp", "127.0.0.1:0"});
    } else {
        args.insert(args.end(), {"--pty", (dir.path / "ttyUTM").string(), "--no-tcp"});
    }

    r2d::test_support::SimProcess sim(R2DSIM_PATH, args, kSimReadyTimeout);
    r2d::interop::MrptTarget target;
    std::unique_ptr<r2d::interop::TcpTap> tap;
    if (scenario.over_tcp) {
        REQUIRE(sim.ready().tcp_port != 0);
        REQUIRE(sim.ready().pty_path.empty());
        tap = std::make_unique<r2d::interop::TcpTap>(sim.ready().tcp_host,
                                                     sim.ready().tcp_port);
        target.tcp_host = "127.0.0.1";
        target.tcp_port = tap->port();
    } else {
        REQUIRE_FALSE(sim.ready().pty_path.empty());
        REQUIRE(sim.ready().tcp_port == 0);
        // MRPT opens the stable symlink, as a user would with a udev name.
        target.serial_path = sim.ready().pty_path;
    }

    // MRPT reads a block until its empty line: a simulator that never ends one would keep
    // doProcessSimple() from returning. The watchdog then kills the simulator, which ends the
    // stream, so that the test fails instead of hanging.
    std::atomic<bool> mrpt_done{false};
    std::atomic<bool> watchdog_fired{false};
    JoiningThread watchdog([&] {
        const auto deadline = std::chrono::steady_clock::now() + kMrptBudget + kWatchdogSlack;
        while (!mrpt_done && std::chrono::steady_clock::now() < deadline) {
            std::this_thread::sleep_for(std::chrono::milliseconds(100));
        }
        if (!mrpt_done) {
            watchdog_fired = true;
            std::cerr << "[interop] MRPT still busy after its budget: killing r2dsim\n";
            kill(sim.pid(), SIGKILL);
        }
    });
    const MrptRun run = r2d::interop::run_mrpt(target, scenario.intensity, kWantedScans,
                                               kMrptBudget, watchdog_fired);
    mrpt_done = true;
    watchdog.join();

    std::vector<r2d::interop::TappedConnection> connections;
    if (tap) {
        connections = tap->connections();
        for (const auto& error : tap->errors()) std::cerr << "[interop] tap: " << error << '\n';
    }
    const std::string sim_end = sim.stop(std::chrono::milliseconds(5000)).description;
    std::cerr << "[interop] MRPT sent: " << join(run.sent_commands, ", ") << '\n';

    INFO("r2dsim ended: " << sim_end);
    {
        INFO("MRPT log (last lines, frames left out):\n" << last_log_lines(run, 12));
        REQUIRE_FALSE(watchdog_fired);
        REQUIRE(run.turned_on);
        REQUIRE(run.scans.size() == kWantedScans);
        CHECK(run.hardware_errors == 0);
        CHECK(run.turned_off);
    }

    // The exact request sequence MRPT uses when every reply is right: it runs its whole start
    // twice (seemingly because turnOn()'s first stream open calls initialize(), which runs
    // turnOn() again), then switches the laser off twice (turnOff(), then its destructor). A
    // retry or an aborted start caused by a wrong reply changes this sequence.
    std::vector<std::string> one_start = {"QT", "QT"};
    if (!scenario.over_tcp) one_start.push_back("SS115200");
    one_start.push_back("SCIP2.0");
    if (!scenario.over_tcp) one_start.push_back("SCIP2.0");
    one_start.insert(one_start.end(), {"BM", "HS0", "PP", "VV", scenario.scan_request()});
    std::vector<std::string> expected_requests = one_start;
    expected_requests.insert(expected_requests.end(), one_start.begin(), one_start.end());
    expected_requests.insert(expected_requests.end(), {"QT", "QT"});
    CHECK(run.sent_commands == expected_requests);

    const auto truth = r2d::test_support::read_truth_file(truth_path);
    REQUIRE(truth.size() >= run.scans.size());
    check_observations_against_truth(scenario, run, truth);
    if (scenario.over_tcp) check_wire(scenario, run, connections);
}

}  // namespace

TEST_CASE("MRPT CHokuyoURG reads r2dsim distance scans (MD) over a pty", "[interop][mrpt][pty]") {
    run_scenario(Scenario{false, false});
}

TEST_CASE("MRPT CHokuyoURG reads r2dsim intensity scans (ME) over a pty", "[interop][mrpt][pty]") {
    run_scenario(Scenario{false, true});
}

TEST_CASE("MRPT CHokuyoURG reads r2dsim distance scans (MD) over TCP", "[interop][mrpt][tcp]") {
    run_scenario(Scenario{true, false});
}

TEST_CASE("MRPT CHokuyoURG reads r2dsim intensity scans (ME) over TCP", "[interop][mrpt][tcp]") {
    run_scenario(Scenario{true, true});
}
