#include "r2d/transport/replay.hpp"

#include "r2d/common/log.hpp"

#include <boost/asio/post.hpp>

#include <algorithm>
#include <cstring>

namespace r2d::transport {
namespace asio = boost::asio;

namespace {
const r2d::log::Logger& replay_log() {
    static const r2d::log::Logger l("replay");
    return l;
}
}  // namespace

ReplayTransport::ReplayTransport(asio::io_context& io, std::string path, ReplayPacing pacing)
    : io_(io), path_(std::move(path)), name_("replay " + path_), pacing_(pacing), pace_timer_(io) {}

ReplayTransport::~ReplayTransport() { close(); }

bool ReplayTransport::load_next() {
    lookahead_offset_ = 0;
    ByteLogRecord rec;
    switch (reader_.next(rec)) {
        case ByteLogReader::Next::record:
            lookahead_ = std::move(rec);
            return true;
        case ByteLogReader::Next::end:
            lookahead_.reset();
            return false;
        case ByteLogReader::Next::error:
            // A damaged tail ends the replay where the damage starts; the bytes before it are good.
            replay_log().error(reader_.error());
            lookahead_.reset();
            return false;
    }
    return false;
}

void ReplayTransport::async_open(OpenHandler handler) {
    auto finish = [this, &handler](Error e) {
        asio::post(io_, [handler = std::move(handler), e = std::move(e)]() { handler(e); });
    };
    if (open_) {
        finish(make_error(name_, "open", std::make_error_code(std::errc::device_or_resource_busy)));
        return;
    }
    bool first_segment = false;
    if (!reader_open_) {
        if (finished_ || !reader_.open(path_).has_value()) {
            finished_ = true;
            Error e;
            e.code = std::make_error_code(std::errc::invalid_argument);
            e.message = reader_.error().empty() ? name_ + ": open: end of replay" : reader_.error();
            finish(std::move(e));
            return;
        }
        reader_open_ = true;
        first_segment = true;
        load_next();
    }
    // Skip to the next segment: an open record, or (hand-written logs without open records) the
    // first record of the file.
    bool found_segment = first_segment;
    while (lookahead_) {
        if (lookahead_->kind == RecordKind::open) {
            now_ns_ = lookahead_->host_ns;
            found_segment = true;
            load_next();
            break;
        }
        if (first_segment) break;
        load_next();
    }
    if (!found_segment) {
        finished_ = true;
        Error e = make_error(name_, "open", std::make_error_code(std::errc::no_such_device));
        e.message = name_ + ": open: end of replay (no recorded connection left)";
        finish(std::move(e));
        return;
    }
    open_ = true;
    segment_ended_ = false;
    anchored_ = false;
    ++stats_.segments_opened;
    ++generation_;
    finish(Error{});
}

void ReplayTransport::async_read_some(std::span<char> buffer, IoHandler handler) {
    if (!open_ || read_handler_) {
        const auto code = open_ ? std::make_error_code(std::errc::operation_in_progress)
                                : std::make_error_code(std::errc::not_connected);
        asio::post(io_, [this, code, handler = std::move(handler)]() {
            handler(make_error(name_, "read", code), 0, now_ns_);
        });
        return;
    }
    read_buffer_ = buffer;
    read_handler_ = std::move(handler);
    try_deliver();
}

void ReplayTransport::try_deliver() {
    if (!read_handler_ || pace_wait_armed_) return;
    auto complete = [this](Error e, std::size_t n) {
        IoHandler h = std::move(read_handler_);
        read_handler_ = nullptr;
        asio::post(io_, [h = std::move(h), e = std::move(e), n, t = now_ns_]() { h(e, n, t); });
    };
    if (!segment_ended_) {
        if (!lookahead_) {
            segment_ended_ = true;
            if (!reader_.error().empty()) replay_log().warn(name_ + ": replay ends early: " + reader_.error());
        } else if (lookahead_->kind == RecordKind::tx) {
            return;  // the host's next request has not been written yet: wait for async_write
        } else if (lookahead_->kind == RecordKind::open) {
            segment_ended_ = true;  // a new connection starts: this one ended without a close record
        } else if (lookahead_->kind == RecordKind::close) {
            now_ns_ = lookahead_->host_ns;
            segment_ended_ = true;
            load_next();
        }
    }
    if (segment_ended_) {
        if (!lookahead_) finished_ = true;
        complete(make_error(name_, "read", eof_error()), 0);
        return;
    }
    // An rx record.
    if (pacing_ == ReplayPacing::recorded) {
        const std::int64_t real_now = monotonic_now_ns();
        if (!anchored_) {
            anchor_rec_ns_ = lookahead_->host_ns;
            anchor_real_ns_ = real_now;
            anchored_ = true;
        }
        const std::int64_t due = anchor_real_ns_ + (lookahead_->host_ns - anchor_rec_ns_);
        if (due > real_now) {
            pace_wait_armed_ = true;
            pace_timer_.expires_after(std::chrono::nanoseconds(due - real_now));
            pace_timer_.async_wait([this, gen = generation_](const boost::system::error_code& ec) {
                if (ec || gen != generation_) return;
                pace_wait_armed_ = false;
                try_deliver();
            });
            return;
        }
    }
    const std::string& bytes = lookahead_->bytes;
    const std::size_t n = std::min(read_buffer_.size(), bytes.size() - lookahead_offset_);
    std::memcpy(read_buffer_.data(), bytes.data() + lookahead_offset_, n);
    lookahead_offset_ += n;
    now_ns_ = lookahead_->host_ns;
    ++stats_.rx_records;
    stats_.rx_bytes += n;
    if (lookahead_offset_ >= bytes.size()) load_next();
    complete(Error{}, n);
}

void ReplayTransport::async_write(std::string bytes, IoHandler handler) {
    if (!open_) {
        asio::post(io_, [this, handler = std::move(handler)]() {
            handler(make_error(name_, "write", std::make_error_code(std::errc::not_connected)), 0, now_ns_);
        });
        return;
    }
    ++stats_.writes;
    if (!segment_ended_ && lookahead_ && lookahead_->kind == RecordKind::tx) {
        if (lookahead_->bytes != bytes) {
            ++stats_.write_mismatches;
            replay_log().debug(name_ + ": write differs from the recording");
        }
        now_ns_ = lookahead_->host_ns;
        load_next();
        if (pacing_ == ReplayPacing::recorded) {
            anchor_rec_ns_ = now_ns_;
            anchor_real_ns_ = monotonic_now_ns();
            anchored_ = true;
        }
    } else {
        ++stats_.unexpected_writes;
        replay_log().debug(name_ + ": write with no matching record in the recording");
    }
    const std::size_t n = bytes.size();
    asio::post(io_, [handler = std::move(handler), n, t = now_ns_]() { handler(Error{}, n, t); });
    try_deliver();
}

void ReplayTransport::close() noexcept {
    ++generation_;
    pace_wait_armed_ = false;
    pace_timer_.cancel();
    open_ = false;
    if (read_handler_) {
        IoHandler h = std::move(read_handler_);
        read_handler_ = nullptr;
        try {
            asio::post(io_, [this, h = std::move(h)]() {
                h(make_error(name_, "read", boost::system::error_code(asio::error::operation_aborted)), 0,
                  now_ns_);
            });
        } catch (...) {
            // post can only fail on allocation; the handler is then dropped, which is all we can do.
        }
    }
}

}  // namespace r2d::transport
