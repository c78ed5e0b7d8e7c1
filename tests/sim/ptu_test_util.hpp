// A PTU-D48E device core on a hand-driven simulated clock.
#pragma once

#include "r2d/sim/ptu_device.hpp"

#include <string>
#include <vector>

namespace r2d::sim::test {

inline constexpr std::int64_t kPtuMs = 1'000'000;

/// A fast line (1 Mbaud: 10 us a byte) so that exact-byte tests need short waits; no base-speed
/// jump and resets that home without seeking an index, so that the motion tests' numbers are the
/// plain trapezoid's (the factory base speed and homing have tests of their own).
inline PtuConfig fast_ptu_config() {
    PtuConfig c;
    c.baud = 1'000'000.0;
    for (PtuAxisConfig* a : {&c.pan, &c.tilt}) {
        a->base_speed = 0;
        a->reset_seek_counts = 0;
    }
    return c;
}

struct PtuHarness {
    explicit PtuHarness(PtuConfig cfg = fast_ptu_config()) : device(std::move(cfg), 0) {}

    std::string send(std::string_view bytes, double wait_ms = 5) {
        device.receive(bytes, now);
        return run(wait_ms);
    }
    /// Advances the clock by `ms` in 0.1 ms polls and returns the data bytes emitted for the
    /// serial line (the unit's own messages also go out on TCP as copies of their own).
    std::string run(double ms) {
        std::string out;
        for (auto& c : chunks(ms))
            if (c.kind == PtuChunkKind::data && c.link != PtuLink::tcp) out += c.bytes;
        return out;
    }
    std::vector<PtuChunk> chunks(double ms) {
        std::vector<PtuChunk> all;
        const std::int64_t end = now + static_cast<std::int64_t>(ms * kPtuMs);
        while (now < end) {
            now = std::min(end, now + kPtuMs / 10);
            for (auto& c : device.poll(now)) all.push_back(std::move(c));
        }
        return all;
    }

    PtuDevice device;
    std::int64_t now = 0;
};

}  // namespace r2d::sim::test
