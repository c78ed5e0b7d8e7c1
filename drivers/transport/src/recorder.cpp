#include "r2d/transport/recorder.hpp"

#include "r2d/common/log.hpp"

namespace r2d::transport {

namespace {
const r2d::log::Logger& recorder_log() {
    static const r2d::log::Logger l("recorder");
    return l;
}
}  // namespace

Recorder::Recorder(std::unique_ptr<Transport> inner, const std::string& log_path, const std::string& note)
    : inner_(std::move(inner)) {
    std::string description = "r2d byte log; source " + inner_->name() + "; clock CLOCK_MONOTONIC";
    if (!note.empty()) description += "; " + note;
    if (auto opened = writer_.open(log_path, description); !opened) {
        log_error_ = opened.error().message;
        recorder_log().error(log_error_);
    }
}

Recorder::~Recorder() {
    close();
    writer_.close();
}

void Recorder::append(RecordKind kind, std::string_view bytes) {
    if (!writer_.is_open() || !log_error_.empty()) return;
    if (auto appended = writer_.append(inner_->now_ns(), kind, bytes); !appended) {
        log_error_ = appended.error().message;
        recorder_log().error(log_error_ + " (recording stopped, the device keeps running)");
    }
}

void Recorder::flush() {
    if (!writer_.is_open() || !log_error_.empty()) return;
    if (auto flushed = writer_.flush(); !flushed) log_error_ = flushed.error().message;
}

void Recorder::async_open(OpenHandler handler) {
    inner_->async_open([this, handler = std::move(handler)](const Error& e) {
        if (!e) {
            append(RecordKind::open, inner_->name());
            segment_open_ = true;
        }
        handler(e);
    });
}

void Recorder::async_read_some(std::span<char> buffer, IoHandler handler) {
    inner_->async_read_some(buffer, [this, buffer, handler = std::move(handler)](
                                        const Error& e, std::size_t n, std::int64_t host_ns) {
        if (n > 0 && writer_.is_open() && log_error_.empty()) {
            if (auto appended = writer_.append(host_ns, RecordKind::rx, std::string_view(buffer.data(), n)); !appended) {
                log_error_ = appended.error().message;
                recorder_log().error(log_error_ + " (recording stopped, the device keeps running)");
            }
        }
        if (e && !is_aborted(e.code) && segment_open_) {
            segment_open_ = false;
            append(RecordKind::close, e.message);
            flush();
        }
        handler(e, n, host_ns);
    });
}

void Recorder::async_write(std::string bytes, IoHandler handler) {
    // The bytes are logged on completion, with the time the transport hands over (the write's
    // start), as a replay consumes them.
    auto copy = std::make_shared<std::string>(bytes);
    inner_->async_write(std::move(bytes), [this, copy, handler = std::move(handler)](
                                              const Error& e, std::size_t n, std::int64_t host_ns) {
        if (!e && writer_.is_open() && log_error_.empty()) {
            if (auto appended = writer_.append(host_ns, RecordKind::tx, *copy); !appended) {
                log_error_ = appended.error().message;
                recorder_log().error(log_error_ + " (recording stopped, the device keeps running)");
            }
        }
        handler(e, n, host_ns);
    });
}

void Recorder::close() noexcept {
    if (segment_open_) {
        segment_open_ = false;
        append(RecordKind::close, "closed by host");
        flush();
    }
    inner_->close();
}

}  // namespace r2d::transport
