// SCIP 2.0 decode throughput on one core: N realistic 1081-step ME (distance + intensity) and MD
// (distance only) data blocks, built with the reply encoder, decoded as one buffer several times.
// Prints scans/s and MB/s (best and median of the repetitions). Figures only, no pass/fail.
//
//   scip_decode_bench [scans=20000] [repetitions=7] [chunk_bytes=0 (whole buffer)]
#include "r2d/scip/decoder.hpp"
#include "r2d/scip/reply_encoder.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <numbers>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <random>
#include <string>
#include <vector>

namespace {

using r2d::scip::Command;
using r2d::scip::Decoder;

constexpr std::size_t kSteps = 1081;

/// A room-like profile: walls 500..30000 mm, noise, a few error codes, intensities falling with range.
void make_scan(std::mt19937& rng, std::uint32_t scan_index, std::vector<std::uint32_t>& ranges,
               std::vector<std::uint32_t>& intensities) {
    std::normal_distribution<double> noise(0.0, 10.0);
    std::uniform_int_distribution<int> dropout(0, 199);
    ranges.resize(kSteps);
    intensities.resize(kSteps);
    const double phase = 0.01 * scan_index;
    for (std::size_t i = 0; i < kSteps; ++i) {
        const double angle = (static_cast<double>(i) - 540.0) * (std::numbers::pi / 720.0);
        const double wall = 500.0 + 14750.0 * (1.0 + std::sin(3.0 * angle + phase));
        double r = std::clamp(wall + noise(rng), 500.0, 30000.0);
        auto range = static_cast<std::uint32_t>(r);
        if (dropout(rng) == 0) range = 1;  // no object
        ranges[i] = range;
        intensities[i] = static_cast<std::uint32_t>(std::clamp(16000.0 * 1000.0 / (r + 1000.0), 100.0, 16000.0));
    }
}

std::string build_stream(Command c, std::size_t scans) {
    std::mt19937 rng(12345);
    std::vector<std::uint32_t> ranges, intensities;
    const bool with_intensity = c == Command::me;
    const std::string request_echo = with_intensity ? "ME0000108001000" : "MD0000108001000";
    std::string out;
    out.reserve(scans * (with_intensity ? 6800 : 3400));
    for (std::size_t s = 0; s < scans; ++s) {
        make_scan(rng, static_cast<std::uint32_t>(s), ranges, intensities);
        out += request_echo;
        out += '\n';
        r2d::scip::append_status_line(out, r2d::scip::Status::of('9', '9'));
        r2d::scip::append_timestamp_line(out, static_cast<std::uint32_t>(1000 + 25 * s));
        r2d::scip::append_data_lines(out, ranges, with_intensity ? intensities : std::vector<std::uint32_t>{}, 3);
        out += '\n';
    }
    return out;
}

struct Run {
    double seconds = 0;
    std::size_t scans = 0;
    std::size_t errors = 0;
    std::uint64_t checksum = 0;  // keeps the work observable
};

Run decode_once(const std::string& stream, std::size_t chunk_bytes) {
    Decoder dec;
    Run run;
    const auto t0 = std::chrono::steady_clock::now();
    std::string_view rest = stream;
    while (!rest.empty()) {
        std::string_view chunk = chunk_bytes ? rest.substr(0, chunk_bytes) : rest;
        rest.remove_prefix(chunk.size());
        while (!chunk.empty()) {
            const Decoder::Result r = dec.feed(chunk);
            chunk.remove_prefix(r.consumed);
            if (r.outcome == Decoder::Outcome::reply) {
                ++run.scans;
                const auto& reply = dec.reply();
                run.checksum += reply.ranges_mm[540] + (reply.intensities.empty() ? 0 : reply.intensities[540]);
            } else if (r.outcome == Decoder::Outcome::error) {
                ++run.errors;
            }
        }
    }
    run.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    return run;
}

void bench(const char* name, Command c, std::size_t scans, int repetitions, std::size_t chunk_bytes) {
    const std::string stream = build_stream(c, scans);
    std::vector<double> seconds;
    Run last;
    for (int i = 0; i < repetitions; ++i) {
        last = decode_once(stream, chunk_bytes);
        seconds.push_back(last.seconds);
    }
    std::sort(seconds.begin(), seconds.end());
    const double best = seconds.front();
    const double median = seconds[seconds.size() / 2];
    const double mb = static_cast<double>(stream.size()) / 1e6;
    std::printf("%-28s scans=%zu bytes/scan=%zu errors=%zu\n", name, last.scans, stream.size() / scans, last.errors);
    std::printf("    best   %10.0f scans/s %8.1f MB/s\n", static_cast<double>(scans) / best, mb / best);
    std::printf("    median %10.0f scans/s %8.1f MB/s\n", static_cast<double>(scans) / median, mb / median);
    std::printf("    (check %llu)\n", static_cast<unsigned long long>(last.checksum));
}

}  // namespace

int main(int argc, char** argv) {
    const std::size_t scans = argc > 1 ? std::strtoul(argv[1], nullptr, 10) : 20000;
    const int repetitions = argc > 2 ? std::atoi(argv[2]) : 7;
    const std::size_t chunk_bytes = argc > 3 ? std::strtoul(argv[3], nullptr, 10) : 0;
    if (scans == 0 || repetitions <= 0) {
        std::fprintf(stderr, "usage: %s [scans>0] [repetitions>0] [chunk_bytes]\n", argv[0]);
        return 2;
    }
    std::printf("SCIP decode, one core, %zu scans of %zu steps, %d repetitions, %s\n", scans, kSteps, repetitions,
                chunk_bytes ? (std::to_string(chunk_bytes) + "-byte chunks").c_str() : "whole buffer");
    bench("ME (distance + intensity)", Command::me, scans, repetitions, chunk_bytes);
    bench("MD (distance)", Command::md, scans, repetitions, chunk_bytes);
    return 0;
}
