#include "r2d/transport/tcp.hpp"

#include "write_queue.hpp"

#include <boost/asio/connect.hpp>
#include <boost/asio/post.hpp>

namespace r2d::transport {
namespace asio = boost::asio;
using asio::ip::tcp;

TcpTransport::TcpTransport(asio::io_context& io, std::string host, std::string port,
                           TcpOptions options)
    : io_(io),
      host_(std::move(host)),
      port_(std::move(port)),
      name_("tcp " + host_ + ":" + port_),
      options_(options),
      resolver_(io),
      socket_(io),
      connect_timer_(io),
      writes_(std::make_unique<detail::WriteQueue<tcp::socket>>()) {}

TcpTransport::~TcpTransport() { close(); }

void TcpTransport::async_open(OpenHandler handler) {
    if (socket_.is_open()) {
        asio::post(io_, [this, handler = std::move(handler)]() {
            handler(make_error(name_, "connect", std::make_error_code(std::errc::already_connected)));
        });
        return;
    }
    const std::uint64_t gen = ++open_generation_;
    connected_ = false;
    // One shared completion: whichever of connect/timeout finishes first answers the caller.
    auto done = std::make_shared<OpenHandler>(std::move(handler));
    auto finish = [this, done, gen](Error e) {
        if (!*done) return;
        OpenHandler h = std::move(*done);
        *done = nullptr;
        boost::system::error_code ignored;
        connect_timer_.cancel();
        if (e || gen != open_generation_) {
            if (!e) e = make_error(name_, "connect", boost::system::error_code(asio::error::operation_aborted));
            if (gen == open_generation_) socket_.close(ignored);
        } else {
            connected_ = true;
            socket_.set_option(tcp::no_delay(true), ignored);
        }
        h(e);
    };
    connect_timer_.expires_after(options_.connect_timeout);
    connect_timer_.async_wait([this, finish, gen](const boost::system::error_code& ec) {
        if (ec || gen != open_generation_) return;
        resolver_.cancel();
        boost::system::error_code ignored;
        socket_.close(ignored);
        finish(make_error(name_, "connect", std::make_error_code(std::errc::timed_out)));
    });
    resolver_.async_resolve(
        host_, port_,
        [this, finish](const boost::system::error_code& ec, const tcp::resolver::results_type& results) {
            if (ec) {
                finish(make_error(name_, "resolve", ec));
                return;
            }
            asio::async_connect(socket_, results,
                                [finish, this](const boost::system::error_code& cec, const tcp::endpoint&) {
                                    if (cec) finish(make_error(name_, "connect", cec));
                                    else finish(Error{});
                                });
        });
}

void TcpTransport::async_read_some(std::span<char> buffer, IoHandler handler) {
    if (!is_open()) return detail::fail_later(io_.get_executor(), name_, "read", std::errc::not_connected, std::move(handler));
    detail::read_some(socket_, name_, buffer, std::move(handler));
}

void TcpTransport::async_write(std::string bytes, IoHandler handler) {
    if (!is_open()) return detail::fail_later(io_.get_executor(), name_, "write", std::errc::not_connected, std::move(handler));
    writes_->push(socket_, name_, std::move(bytes), std::move(handler));
}

void TcpTransport::close() noexcept {
    ++open_generation_;
    connected_ = false;
    boost::system::error_code ignored;
    connect_timer_.cancel();
    resolver_.cancel();
    if (socket_.is_open()) {
        socket_.shutdown(tcp::socket::shutdown_both, ignored);
        socket_.close(ignored);
    }
    writes_->abort_all(io_.get_executor(), name_);
}

}  // namespace r2d::transport
