#include "r2d/common/log.hpp"

#include <spdlog/sinks/stdout_sinks.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <atomic>
#include <cstdlib>

namespace r2d::log {
namespace {

spdlog::level::level_enum to_spd(Level l) {
    switch (l) {
        case Level::trace: return spdlog::level::trace;
        case Level::debug: return spdlog::level::debug;
        case Level::info: return spdlog::level::info;
        case Level::warn: return spdlog::level::warn;
        case Level::error: return spdlog::level::err;
        case Level::critical: return spdlog::level::critical;
        case Level::off: return spdlog::level::off;
    }
    return spdlog::level::info;
}

Level initial_level() {
    Level l = Level::info;
    if (const char* env = std::getenv("R2D_LOG_LEVEL")) parse_level(env, l);
    return l;
}

std::atomic<Level>& threshold() {
    static std::atomic<Level> level{initial_level()};
    return level;
}

}  // namespace

struct Capture::Impl {
    mutable std::mutex mutex;
    std::vector<Record> records;
    bool quiet = true;
};

namespace {

struct Output {
    std::mutex mutex;
    std::shared_ptr<spdlog::logger> logger;
    std::vector<std::shared_ptr<Capture::Impl>> captures;

    Output() {
        auto sink = std::make_shared<spdlog::sinks::stderr_sink_mt>();
        logger = std::make_shared<spdlog::logger>("r2d", std::move(sink));
        // journald stamps each line itself; under a terminal the time is still useful.
        logger->set_pattern("%H:%M:%S.%e %^%l%$ %v");
        logger->set_level(spdlog::level::trace);
        logger->flush_on(spdlog::level::warn);
    }
};

Output& output() {
    static Output out;
    return out;
}

}  // namespace

bool parse_level(std::string_view name, Level& out) noexcept {
    static constexpr std::pair<std::string_view, Level> table[] = {
        {"trace", Level::trace}, {"debug", Level::debug}, {"info", Level::info},
        {"warn", Level::warn},   {"warning", Level::warn}, {"error", Level::error},
        {"critical", Level::critical}, {"off", Level::off}};
    for (const auto& [text, level] : table) {
        if (text == name) {
            out = level;
            return true;
        }
    }
    return false;
}

std::string_view to_string(Level l) noexcept {
    switch (l) {
        case Level::trace: return "trace";
        case Level::debug: return "debug";
        case Level::info: return "info";
        case Level::warn: return "warn";
        case Level::error: return "error";
        case Level::critical: return "critical";
        case Level::off: return "off";
    }
    return "?";
}

void set_level(Level l) { threshold().store(l); }
Level level() { return threshold().load(std::memory_order_relaxed); }

void write(Level lvl, std::string_view component, std::string_view message) noexcept {
    if (lvl < level() || lvl == Level::off) return;
    try {
        Output& out = output();
        std::lock_guard lock(out.mutex);
        bool quiet = false;
        for (const auto& cap : out.captures) {
            std::lock_guard cap_lock(cap->mutex);
            cap->records.push_back(Record{lvl, std::string(component), std::string(message)});
            quiet = quiet || cap->quiet;
        }
        if (!quiet) {
            // The logger's name is fixed; the component goes into the message instead so that
            // one sink serves every component without registering loggers dynamically.
            out.logger->log(to_spd(lvl), "[{}] {}", component, message);
        }
    } catch (...) {
        // Logging must never take the daemon down.
    }
}

bool Throttle::log(const Logger& logger, Level lvl, std::string_view key, std::string_view message,
                   Clock::time_point now) {
    std::uint64_t suppressed = 0;
    {
        std::lock_guard lock(mutex_);
        auto [it, inserted] = entries_.try_emplace(std::string(key));
        Entry& e = it->second;
        if (!inserted && now - e.last < interval_) {
            ++e.suppressed;
            return false;
        }
        suppressed = e.suppressed;
        e.suppressed = 0;
        e.last = now;
    }
    if (suppressed == 0) {
        write(lvl, logger.component(), message);
    } else {
        std::string text(message);
        text += " (+" + std::to_string(suppressed) + " suppressed)";
        write(lvl, logger.component(), text);
    }
    return true;
}

Capture::Capture(bool quiet) : impl_(std::make_shared<Impl>()) {
    impl_->quiet = quiet;
    Output& out = output();
    std::lock_guard lock(out.mutex);
    out.captures.push_back(impl_);
}

Capture::~Capture() {
    Output& out = output();
    std::lock_guard lock(out.mutex);
    std::erase(out.captures, impl_);
}

std::vector<Record> Capture::records() const {
    std::lock_guard lock(impl_->mutex);
    return impl_->records;
}

std::size_t Capture::count(std::string_view needle, Level at_least) const {
    std::lock_guard lock(impl_->mutex);
    return static_cast<std::size_t>(std::count_if(
        impl_->records.begin(), impl_->records.end(), [&](const Record& r) {
            return r.level >= at_least && r.message.find(needle) != std::string::npos;
        }));
}

void Capture::clear() {
    std::lock_guard lock(impl_->mutex);
    impl_->records.clear();
}

}  // namespace r2d::log
