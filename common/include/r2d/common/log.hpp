// Logging facade over spdlog. spdlog stays out of public headers; callers see levels, a logger
// per component, throttling of repeated device errors and a capturing sink for tests.
// Output goes to stderr, which journald reads under systemd.
#pragma once

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <mutex>
#include <string>
#include <string_view>
#include <unordered_map>
#include <vector>

namespace r2d::log {

enum class Level : std::uint8_t { trace, debug, info, warn, error, critical, off };

/// Parses "trace", "debug", "info", "warn", "error", "critical", "off"; false otherwise.
bool parse_level(std::string_view name, Level& out) noexcept;
[[nodiscard]] std::string_view to_string(Level l) noexcept;

/// Sets the global threshold (default info, or $R2D_LOG_LEVEL when set at first use).
void set_level(Level l);
[[nodiscard]] Level level();

/// Writes one message for `component` at `level`. Never throws.
void write(Level level, std::string_view component, std::string_view message) noexcept;

/// A named logger: cheap to copy, formats nothing when the level is filtered out.
class Logger {
public:
    explicit Logger(std::string component) : component_(std::move(component)) {}
    void trace(std::string_view m) const noexcept { emit(Level::trace, m); }
    void debug(std::string_view m) const noexcept { emit(Level::debug, m); }
    void info(std::string_view m) const noexcept { emit(Level::info, m); }
    void warn(std::string_view m) const noexcept { emit(Level::warn, m); }
    void error(std::string_view m) const noexcept { emit(Level::error, m); }
    [[nodiscard]] bool enabled(Level l) const noexcept { return l >= level(); }
    [[nodiscard]] const std::string& component() const noexcept { return component_; }

private:
    void emit(Level l, std::string_view m) const noexcept {
        if (enabled(l)) write(l, component_, m);
    }
    std::string component_;
};

/// Throttles a repeated message: the first occurrence of a key is logged, then at most one per
/// `interval`, with the number suppressed in between appended ("(+41 suppressed)"). Device
/// errors at 40 Hz would otherwise flood the journal.
class Throttle {
public:
    using Clock = std::chrono::steady_clock;
    explicit Throttle(Clock::duration interval = std::chrono::seconds(5)) : interval_(interval) {}
    /// Logs `message` through `logger` unless `key` was logged less than `interval` ago.
    /// Returns true when it was written.
    bool log(const Logger& logger, Level level, std::string_view key, std::string_view message,
             Clock::time_point now = Clock::now());

private:
    struct Entry {
        Clock::time_point last;
        std::uint64_t suppressed = 0;
    };
    Clock::duration interval_;
    std::mutex mutex_;
    std::unordered_map<std::string, Entry> entries_;
};

/// One captured message.
struct Record {
    Level level;
    std::string component;
    std::string message;
};

/// Captures every message written while it lives (in addition to the normal output, which it
/// silences when `quiet`). For tests: assert on what was logged.
class Capture {
public:
    explicit Capture(bool quiet = true);
    ~Capture();
    Capture(const Capture&) = delete;
    Capture& operator=(const Capture&) = delete;

    [[nodiscard]] std::vector<Record> records() const;
    /// Number of records at `level` or above whose message contains `needle`.
    [[nodiscard]] std::size_t count(std::string_view needle, Level at_least = Level::trace) const;
    void clear();

    struct Impl;  ///< implementation detail, shared with the output registry

private:
    std::shared_ptr<Impl> impl_;
};

}  // namespace r2d::log
