// What the serial and TCP transports share on their asio streams: the read completion in the
// Transport convention, the failure of an operation on a closed stream, and a write queue
// (asio::async_write calls must not overlap, but the Transport contract lets callers queue several).
#pragma once

#include "r2d/transport/transport.hpp"

#include <boost/asio/post.hpp>
#include <boost/asio/write.hpp>

#include <deque>
#include <memory>
#include <span>
#include <string>
#include <system_error>

namespace r2d::transport::detail {

/// Completes `handler` with `errc` on a later turn of `ex`, never inline: the caller may still be
/// inside its own completion handler. `name` must outlive the posted handler.
inline void fail_later(const boost::asio::any_io_executor& ex, const std::string& name, const char* operation,
                       std::errc errc, Transport::IoHandler handler) {
    boost::asio::post(ex, [&name, operation, errc, handler = std::move(handler)]() {
        handler(make_error(name, operation, std::make_error_code(errc)), 0, monotonic_now_ns());
    });
}

/// One async_read_some on `stream`, completed with the device name in any error and the host
/// time of the completion. `name` must outlive the operation (it is the transport's member).
template <class Stream>
void read_some(Stream& stream, const std::string& name, std::span<char> buffer, Transport::IoHandler handler) {
    stream.async_read_some(boost::asio::buffer(buffer.data(), buffer.size()),
                           [&name, handler = std::move(handler)](const boost::system::error_code& ec, std::size_t n) {
                               if (ec) handler(make_error(name, "read", ec), n, monotonic_now_ns());
                               else handler(Error{}, n, monotonic_now_ns());
                           });
}

template <class Stream>
class WriteQueue {
public:
    void push(Stream& stream, const std::string& name, std::string bytes, Transport::IoHandler handler) {
        pending_.push_back({std::move(bytes), std::move(handler)});
        if (!in_flight_) start(stream, name);
    }

    /// Called by close(): the in-flight write completes with an abort by itself; queued ones are
    /// failed here. `name` must outlive the posted handlers (it is the transport's member, and
    /// the handlers keep their owner alive).
    void abort_all(const boost::asio::any_io_executor& ex, const std::string& name) {
        ++generation_;
        in_flight_ = false;
        while (!pending_.empty()) {
            Transport::IoHandler h = std::move(pending_.front().handler);
            pending_.pop_front();
            boost::asio::post(ex, [&name, h = std::move(h)]() {
                h(make_error(name, "write",
                             boost::system::error_code(boost::asio::error::operation_aborted)),
                  0, monotonic_now_ns());
            });
        }
    }

private:
    struct Pending {
        std::string bytes;
        Transport::IoHandler handler;
    };

    void start(Stream& stream, const std::string& name) {
        in_flight_ = true;
        auto bytes = std::make_shared<std::string>(std::move(pending_.front().bytes));
        Transport::IoHandler handler = std::move(pending_.front().handler);
        pending_.pop_front();
        // The write's time is taken before the bytes go to the kernel (the Transport contract):
        // a completion that runs late must not make a round trip look shorter than it was.
        const std::int64_t start_ns = monotonic_now_ns();
        // The user handler travels inside the asio handler, so whatever keeps it alive (the
        // driver that owns the transport) keeps this queue alive until the completion runs.
        boost::asio::async_write(
            stream, boost::asio::buffer(*bytes),
            [this, &stream, &name, bytes, start_ns, gen = generation_, handler = std::move(handler)](
                const boost::system::error_code& ec, std::size_t n) {
                if (gen == generation_) {
                    in_flight_ = false;
                    if (!ec && !pending_.empty()) start(stream, name);
                }
                if (ec) handler(make_error(name, "write", ec), n, start_ns);
                else handler(Error{}, n, start_ns);
            });
    }

    std::deque<Pending> pending_;
    bool in_flight_ = false;
    std::uint64_t generation_ = 0;
};

}  // namespace r2d::transport::detail
