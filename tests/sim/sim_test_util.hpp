// Helpers shared by the simulator tests: a device on a hand-driven simulated clock.
#pragma once

#include "r2d/scip/encoding.hpp"
#include "r2d/sim/device.hpp"

#include <map>
#include <memory>
#include <string>
#include <vector>

namespace r2d::sim::test {

inline constexpr std::int64_t kMs = 1'000'000;

/// A pose per step of one scan, for beams that must hit chosen surfaces: the pose for step i is
/// used for every time within half a step of step0 + i * step period.
class ScriptedPose final : public PoseSource {
public:
    ScriptedPose(Pose fallback, std::int64_t step0_ns, double step_ns)
        : fallback_(fallback), step0_ns_(step0_ns), step_ns_(step_ns) {}
    void set(int step, const Pose& p) { poses_[step] = p; }
    Pose pose_at(std::int64_t t_ns) override {
        const auto step = static_cast<int>(std::llround(static_cast<double>(t_ns - step0_ns_) / step_ns_));
        times_.push_back(t_ns);
        const auto it = poses_.find(step);
        return it == poses_.end() ? fallback_ : it->second;
    }
    std::vector<std::int64_t> times_;

private:
    Pose fallback_;
    std::int64_t step0_ns_;
    double step_ns_;
    std::map<int, Pose> poses_;
};

/// A config with no reply jitter and no noise, so replies can be compared byte for byte.
inline DeviceConfig exact_config() {
    DeviceConfig c;
    c.timing.reply_jitter_ms = 0.0;
    c.timing.clock_gain = 1.0;
    c.range.sigma_mm = 0.0;
    return c;
}

/// The default room, sensor at (0, 0, 1) looking along +x with a horizontal scan plane.
inline Scene default_scene() { return Scene(Room{}, {}); }
inline Pose level_pose() { return Pose::from_rpy_deg({0, 0, 1}, {0, 0, 0}); }

struct Harness {
    explicit Harness(DeviceConfig cfg = exact_config(), Scene scene = default_scene(),
                     std::shared_ptr<PoseSource> poses = std::make_shared<StaticPose>(level_pose()))
        : device(std::move(cfg), std::move(scene), std::move(poses), 0) {}

    /// Sends `bytes` now and returns every output byte due within `wait_ms`.
    std::string send(std::string_view bytes, double wait_ms = 5) {
        device.receive(bytes, now);
        return run(wait_ms);
    }
    std::string run(double ms) {
        std::string out;
        for (auto& c : chunks(ms)) out += c.bytes;
        return out;
    }
    /// Advances the clock by `ms` in 1 ms polls and returns the chunks emitted.
    std::vector<OutputChunk> chunks(double ms) {
        std::vector<OutputChunk> all;
        const std::int64_t end = now + static_cast<std::int64_t>(ms * kMs);
        while (now < end) {
            now = std::min(end, now + kMs);
            for (auto& c : device.poll(now)) all.push_back(std::move(c));
        }
        return all;
    }

    Utm30lxDevice device;
    std::int64_t now = 0;
};

/// Splits a reply stream into blocks at "\n\n" (each block keeps its "\n\n").
inline std::vector<std::string> split_blocks(const std::string& s) {
    std::vector<std::string> blocks;
    std::size_t b = 0;
    for (;;) {
        const std::size_t e = s.find("\n\n", b);
        if (e == std::string::npos) break;
        blocks.push_back(s.substr(b, e + 2 - b));
        b = e + 2;
    }
    return blocks;
}

inline std::vector<std::string> split_lines(const std::string& block) {
    std::vector<std::string> lines;
    std::size_t b = 0;
    while (b < block.size()) {
        const std::size_t e = block.find('\n', b);
        if (e == std::string::npos) break;
        lines.push_back(block.substr(b, e - b));
        b = e + 1;
    }
    return lines;
}

/// A status, timestamp or data line (without LF) whose last character is the checksum of the rest.
inline bool line_ok(const std::string& l) {
    return !l.empty() && l.back() == scip::checksum(std::string_view(l).substr(0, l.size() - 1));
}

/// Bytes of a whole-scan MD block: echo, status, stamp, 50 full data lines + 43 chars, empty line.
inline constexpr std::size_t kMdBlockBytes = 16 + 4 + 6 + 50 * 66 + 45 + 1;

}  // namespace r2d::sim::test
