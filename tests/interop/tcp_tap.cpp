#include "tcp_tap.hpp"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <stdexcept>

namespace r2d::interop {
namespace {

std::string errno_text(const std::string& what) { return what + ": " + std::strerror(errno); }

// Writes all of `data`; the relay is the only writer, so a short write just continues.
bool write_all(int fd, const char* data, std::size_t size) {
    while (size > 0) {
        const ssize_t put = ::send(fd, data, size, MSG_NOSIGNAL);
        if (put < 0 && errno == EINTR) continue;
        if (put <= 0) return false;
        data += put;
        size -= static_cast<std::size_t>(put);
    }
    return true;
}

}  // namespace

TcpTap::TcpTap(std::string upstream_host, std::uint16_t upstream_port)
    : upstream_host_(std::move(upstream_host)), upstream_port_(upstream_port) {
    if (pipe2(stop_pipe_, O_CLOEXEC) != 0) throw std::runtime_error(errno_text("pipe2"));
    listen_fd_ = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
    if (listen_fd_ < 0) throw std::runtime_error(errno_text("socket"));
    sockaddr_in address{};
    address.sin_family = AF_INET;
    address.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    address.sin_port = 0;
    if (::bind(listen_fd_, reinterpret_cast<sockaddr*>(&address), sizeof address) != 0 ||
        ::listen(listen_fd_, 4) != 0) {
        throw std::runtime_error(errno_text("bind/listen on 127.0.0.1:0"));
    }
    socklen_t length = sizeof address;
    ::getsockname(listen_fd_, reinterpret_cast<sockaddr*>(&address), &length);
    listen_port_ = ntohs(address.sin_port);
    thread_ = std::thread([this] { run(); });
}

TcpTap::~TcpTap() {
    const char byte = 'x';
    [[maybe_unused]] const ssize_t ignored = ::write(stop_pipe_[1], &byte, 1);
    if (thread_.joinable()) thread_.join();
    ::close(listen_fd_);
    ::close(stop_pipe_[0]);
    ::close(stop_pipe_[1]);
}

std::vector<TappedConnection> TcpTap::connections() const {
    std::lock_guard lock(mutex_);
    return connections_;
}

std::vector<std::string> TcpTap::errors() const {
    std::lock_guard lock(mutex_);
    return errors_;
}

void TcpTap::note_error(const std::string& what) {
    std::lock_guard lock(mutex_);
    errors_.push_back(what);
}

void TcpTap::run() {
    for (;;) {
        pollfd fds[2] = {{stop_pipe_[0], POLLIN, 0}, {listen_fd_, POLLIN, 0}};
        if (::poll(fds, 2, -1) < 0) {
            if (errno == EINTR) continue;
            note_error(errno_text("poll (accept)"));
            return;
        }
        if (fds[0].revents != 0) return;
        if ((fds[1].revents & POLLIN) == 0) continue;
        const int client_fd = ::accept4(listen_fd_, nullptr, nullptr, SOCK_CLOEXEC);
        if (client_fd < 0) {
            note_error(errno_text("accept"));
            continue;
        }
        relay(client_fd);
        ::close(client_fd);
    }
}

void TcpTap::relay(int client_fd) {
    const int upstream_fd = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
    sockaddr_in address{};
    address.sin_family = AF_INET;
    address.sin_port = htons(upstream_port_);
    if (upstream_fd < 0 || ::inet_pton(AF_INET, upstream_host_.c_str(), &address.sin_addr) != 1 ||
        ::connect(upstream_fd, reinterpret_cast<sockaddr*>(&address), sizeof address) != 0) {
        note_error(errno_text("connect to simulator " + upstream_host_ + ':' +
                              std::to_string(upstream_port_)));
        if (upstream_fd >= 0) ::close(upstream_fd);
        return;
    }
    // Small SCIP requests must not be held back by Nagle: MRPT waits ~100 ms for each answer.
    const int one = 1;
    ::setsockopt(upstream_fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
    ::setsockopt(client_fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);

    std::size_t index;
    {
        std::lock_guard lock(mutex_);
        connections_.emplace_back();
        index = connections_.size() - 1;
    }
    char buffer[16384];
    for (;;) {
        pollfd fds[3] = {{stop_pipe_[0], POLLIN, 0}, {client_fd, POLLIN, 0}, {upstream_fd, POLLIN, 0}};
        if (::poll(fds, 3, -1) < 0) {
            if (errno == EINTR) continue;
            note_error(errno_text("poll (relay)"));
            break;
        }
        if (fds[0].revents != 0) break;
        bool closed = false;
        for (int side = 1; side <= 2 && !closed; ++side) {
            if (fds[side].revents == 0) continue;
            const int from = fds[side].fd;
            const int to = side == 1 ? upstream_fd : client_fd;
            const ssize_t got = ::recv(from, buffer, sizeof buffer, 0);
            if (got < 0 && errno == EINTR) continue;
            if (got <= 0) {
                closed = true;
                break;
            }
            {
                std::lock_guard lock(mutex_);
                auto& record = side == 1 ? connections_[index].to_sim : connections_[index].to_client;
                record.append(buffer, static_cast<std::size_t>(got));
            }
            if (!write_all(to, buffer, static_cast<std::size_t>(got))) closed = true;
        }
        if (closed) break;
    }
    ::close(upstream_fd);
}

}  // namespace r2d::interop
