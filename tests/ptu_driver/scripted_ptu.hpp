// A scripted PTU-D48E peer for the driver's unit tests: a Transport that answers each request
// token with the reference's texts (shared/reference/ptu-d48e.md §2.5/§2.6), with the factory
// defaults a driver must change (echo on, verbose), and with faults the test scripts: lost
// replies, device errors, unsolicited text, limit events, unplugging, refused opens.
// Host times are deterministic: a write completes at monotonic_now_ns(), its reply's last byte is
// stamped `reply_latency_ns` later (the bytes before it `reply_byte_ns` apart, as on a paced
// line, or all at once), and the unit "reads" its position `read_delay_ns` after the write.
#pragma once

#include "r2d/ptu/commands.hpp"
#include "r2d/transport/transport.hpp"

#include <boost/asio/error.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/post.hpp>
#include <boost/asio/steady_timer.hpp>

#include <cctype>
#include <chrono>
#include <cmath>
#include <deque>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <utility>
#include <vector>

namespace r2d::test {

class ScriptedPtu final : public transport::Transport {
public:
    struct Shared {
        // Device state.
        bool echo = true;
        bool verbose = true;
        std::string banner = "FLIR Pan-Tilt Unit PAN-TILT controller\r\n* Firmware v3.5.2\r\nInitializing...\r\n";
        std::int64_t pan_min = -27067, pan_max = 27067, tilt_min = -27999, tilt_max = 9333;
        /// Pan counts at a host time; default: still at 0.
        std::function<std::int64_t(std::int64_t host_ns)> pan_counts = [](std::int64_t) { return 0; };
        std::int64_t tilt_counts = 0;
        std::int64_t tilt_target = 0;
        int tilt_polls_to_arrive = 3;  ///< TP queries until the tilt reaches a new target
        // Faults and overrides.
        std::map<std::string, int> drop_replies;         ///< token -> replies to lose
        std::map<std::string, std::string> errors;        ///< token -> `! text`
        std::map<std::string, std::string> overrides;     ///< token -> raw reply bytes
        std::string after_next_reply;                     ///< bytes sent right after the next reply
        /// The next `late_replies` replies go out `late_by` late, as with r2dsim's late_reply
        /// fault: the unit answers in order, so the replies behind a late one wait for it.
        int late_replies = 0;
        std::chrono::milliseconds late_by{0};
        int refuse_opens = 0;
        /// For this long after each open the unit answers nothing (still powering up); then it
        /// sends everything it owes, in order.
        std::chrono::milliseconds busy_after_open{0};
        // Timing.
        std::int64_t reply_latency_ns = 12'000'000;
        /// A reply's bytes arrive one by one this far apart, the last reply_latency_ns after the
        /// write: a line paced at 9600 baud. 0: each reply arrives whole (a network interface).
        std::int64_t reply_byte_ns = 1'041'666;
        /// Replies arrive in real time: the first byte reply_latency_ns after the write, the
        /// others reply_byte_ns apart (a slow line), each read not before its stamp.
        bool real_time = false;
        std::int64_t read_delay_ns = 4'000'000;
        // What happened.
        std::vector<std::string> received;  ///< tokens in order, as sent (no delimiter)
        int opens = 0;
        std::vector<std::int64_t> write_ns;  ///< completion time of each write
    };

    ScriptedPtu(boost::asio::io_context& io, std::shared_ptr<Shared> s)
        : io_(io), s_(std::move(s)), busy_timer_(io), pace_timer_(io), late_timer_(io) {}
    ~ScriptedPtu() override { close(); }

    [[nodiscard]] const std::string& name() const noexcept override { return name_; }
    void async_open(OpenHandler h) override {
        boost::asio::post(io_, [this, h = std::move(h)] {
            if (s_->refuse_opens > 0) {
                --s_->refuse_opens;
                h(transport::make_error(name_, "open", std::make_error_code(std::errc::connection_refused)));
                return;
            }
            open_ = true;
            ++s_->opens;
            s_->echo = true;  // a new connection of this peer starts from the factory defaults
            s_->verbose = true;
            if (!s_->banner.empty()) push(s_->banner, transport::monotonic_now_ns());
            if (s_->busy_after_open.count() > 0) hold_replies(s_->busy_after_open);
            h(transport::Error{});
        });
    }
    void async_read_some(std::span<char> buf, IoHandler h) override {
        buf_ = buf;
        reader_ = std::move(h);
        deliver();
    }
    void async_write(std::string bytes, IoHandler h) override {
        const std::int64_t now = transport::monotonic_now_ns();
        s_->write_ns.push_back(now);
        const std::size_t n = bytes.size();
        boost::asio::post(io_, [h = std::move(h), n, now, open = open_, this] {
            if (!open) h(transport::make_error(name_, "write", std::make_error_code(std::errc::bad_file_descriptor)), 0, now);
            else h(transport::Error{}, n, now);
        });
        if (!open_) return;
        pending_ += bytes;
        std::size_t start = 0;
        for (std::size_t i = 0; i < pending_.size(); ++i) {
            const char c = pending_[i];
            if (c != ' ' && c != '\r' && c != '\n') continue;
            if (i > start) answer(pending_.substr(start, i - start), pending_.substr(start, i + 1 - start), now);
            start = i + 1;
        }
        pending_.erase(0, start);
    }
    void close() noexcept override {
        if (!open_) return;
        open_ = false;
        chunks_.clear();
        owed_.clear();
        busy_ = false;
        busy_timer_.cancel();
        pace_timer_.cancel();
        late_timer_.cancel();
        late_.clear();
        if (reader_) {
            auto h = std::move(reader_);
            reader_ = nullptr;
            boost::asio::post(io_, [h = std::move(h), this] {
                h(transport::make_error(name_, "read", boost::system::error_code(boost::asio::error::operation_aborted)), 0,
                  transport::monotonic_now_ns());
            });
        }
    }
    [[nodiscard]] bool is_open() const noexcept override { return open_; }

    /// The device goes away: the pending read ends with end of stream.
    void unplug() {
        if (!open_) return;
        open_ = false;
        chunks_.clear();
        if (reader_) {
            auto h = std::move(reader_);
            reader_ = nullptr;
            boost::asio::post(io_, [h = std::move(h), this] { h(transport::make_error(name_, "read", transport::eof_error()), 0, transport::monotonic_now_ns()); });
        }
    }
    /// Bytes the unit sends on its own (limit events, text).
    void inject(const std::string& bytes) { push(bytes, transport::monotonic_now_ns()); }

private:
    static std::string upper(std::string t) {
        for (auto& c : t) c = static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
        return t;
    }

    std::string body(const std::string& tok, std::int64_t write_ns) {
        using namespace r2d::ptu;
        const Request req = parse_request(tok);
        const bool v = s_->verbose;
        auto val = [&](const std::string& words, std::int64_t x, const std::string& unit = {}) {
            return v ? "* " + words + " " + std::to_string(x) + unit + "\r\n" : "* " + std::to_string(x) + "\r\n";
        };
        switch (req.command) {
            case Command::ed: s_->echo = false; return "*\r\n";
            case Command::ee: s_->echo = true; return "*\r\n";
            case Command::ft: s_->verbose = false; return "*\r\n";
            case Command::fv: s_->verbose = true; return "*\r\n";
            case Command::pr: return v ? "* 23.142857 seconds arc per position\r\n" : "* 23.142857\r\n";
            case Command::tr: return v ? "* 11.571429 seconds arc per position\r\n" : "* 11.571429\r\n";
            case Command::pn: return val("Minimum Pan position is", s_->pan_min);
            case Command::px: return val("Maximum Pan position is", s_->pan_max);
            case Command::tn: return val("Minimum Tilt position is", s_->tilt_min);
            case Command::tx: return val("Maximum Tilt position is", s_->tilt_max);
            case Command::pu: return val("Maximum Pan speed is", 12000, " positions/sec");
            case Command::tu: return val("Maximum Tilt speed is", 12000, " positions/sec");
            case Command::pl: return val("Minimum Pan speed is", 0, " positions/sec");
            case Command::tl: return val("Minimum Tilt speed is", 0, " positions/sec");
            case Command::v: return "* Pan-Tilt Controller v3.5.2, (C)2010-2022 Teledyne FLIR\r\n";
            case Command::pp:
                if (req.argument) {
                    if (*req.argument > s_->pan_max) return "! Maximum allowable Pan position is " + std::to_string(s_->pan_max) + "\r\n";
                    return "*\r\n";
                }
                return val("Current Pan position is", s_->pan_counts(write_ns + s_->read_delay_ns));
            case Command::tp:
                if (req.argument) {
                    if (*req.argument > s_->tilt_max) return "! Maximum allowable Tilt position is " + std::to_string(s_->tilt_max) + "\r\n";
                    if (*req.argument < s_->tilt_min) return "! Minimum allowable Tilt position is " + std::to_string(s_->tilt_min) + "\r\n";
                    s_->tilt_target = *req.argument;
                    polls_left_ = s_->tilt_polls_to_arrive;
                    return "*\r\n";
                }
                if (s_->tilt_counts != s_->tilt_target && --polls_left_ <= 0) s_->tilt_counts = s_->tilt_target;
                return val("Current Tilt position is", s_->tilt_counts);
            case Command::a:
                s_->tilt_counts = s_->tilt_target;
                return "*\r\n";
            case Command::unknown: return "! Illegal Command Entered\r\n";
            default: return "*\r\n";
        }
    }

    void answer(const std::string& tok, const std::string& with_delim, std::int64_t write_ns) {
        const std::string key = upper(tok);
        s_->received.push_back(tok);
        std::string out = s_->echo ? with_delim : std::string{};
        std::string reply;
        if (auto it = s_->overrides.find(key); it != s_->overrides.end()) reply = it->second;
        else if (auto e = s_->errors.find(key); e != s_->errors.end()) reply = "! " + e->second + "\r\n";
        else reply = body(tok, write_ns);
        if (auto d = s_->drop_replies.find(key); d != s_->drop_replies.end() && d->second > 0) {
            --d->second;
            return;  // lost: not even the echo
        }
        out += reply;
        out += s_->after_next_reply;
        s_->after_next_reply.clear();
        const std::int64_t done_ns = write_ns + s_->reply_latency_ns;
        if (s_->late_replies > 0 || !late_.empty()) {
            const std::int64_t now = transport::monotonic_now_ns();
            std::int64_t release_ns = std::max(now, late_.empty() ? now : late_.back().host_ns);
            if (s_->late_replies > 0) {
                --s_->late_replies;
                release_ns += std::chrono::duration_cast<std::chrono::nanoseconds>(s_->late_by).count();
            }
            late_.push_back({out, release_ns});
            release_late();
            return;
        }
        if (busy_) {
            owed_.emplace_back(out, done_ns);
            return;
        }
        if (s_->reply_byte_ns <= 0) {
            push(out, done_ns);
            return;
        }
        const auto n = static_cast<std::int64_t>(out.size());
        const std::int64_t first_ns = s_->real_time ? done_ns : done_ns - (n - 1) * s_->reply_byte_ns;
        for (std::int64_t i = 0; i < n; ++i) push(out.substr(static_cast<std::size_t>(i), 1), first_ns + i * s_->reply_byte_ns);
    }

    /// Sends the late replies whose time has come, in order, and waits for the next.
    void release_late() {
        if (late_timer_armed_) return;
        while (!late_.empty() && late_.front().host_ns <= transport::monotonic_now_ns()) {
            push(late_.front().bytes, transport::monotonic_now_ns());
            late_.pop_front();
        }
        if (late_.empty()) return;
        late_timer_armed_ = true;
        late_timer_.expires_after(std::chrono::nanoseconds(late_.front().host_ns - transport::monotonic_now_ns()));
        late_timer_.async_wait([this](const boost::system::error_code& ec) {
            late_timer_armed_ = false;
            if (!ec) release_late();
        });
    }

    /// For `d` the unit answers nothing; then it sends everything it owes, in order.
    void hold_replies(std::chrono::milliseconds d) {
        busy_ = true;
        busy_timer_.expires_after(d);
        busy_timer_.async_wait([this](const boost::system::error_code& ec) {
            if (ec) return;
            busy_ = false;
            for (auto& [bytes, ns] : owed_) push(bytes, transport::monotonic_now_ns());
            owed_.clear();
        });
    }

    void push(const std::string& bytes, std::int64_t host_ns) {
        chunks_.push_back({bytes, host_ns});
        deliver();
    }

    void deliver() {
        if (!reader_ || chunks_.empty() || !open_) return;
        if (const std::int64_t wait_ns = chunks_.front().host_ns - transport::monotonic_now_ns(); s_->real_time && wait_ns > 0) {
            if (pacing_) return;
            pacing_ = true;
            pace_timer_.expires_after(std::chrono::nanoseconds(wait_ns));
            pace_timer_.async_wait([this](const boost::system::error_code& ec) {
                pacing_ = false;
                if (!ec) deliver();
            });
            return;
        }
        auto h = std::move(reader_);
        reader_ = nullptr;
        Chunk c = std::move(chunks_.front());
        chunks_.pop_front();
        const std::size_t n = std::min(c.bytes.size(), buf_.size());
        std::copy_n(c.bytes.data(), n, buf_.data());
        if (n < c.bytes.size()) chunks_.push_front({c.bytes.substr(n), c.host_ns});
        boost::asio::post(io_, [h = std::move(h), n, t = c.host_ns] { h(transport::Error{}, n, t); });
    }

    struct Chunk {
        std::string bytes;
        std::int64_t host_ns;
    };
    boost::asio::io_context& io_;
    std::shared_ptr<Shared> s_;
    std::string name_ = "scripted ptu";
    bool open_ = false;
    std::string pending_;
    std::deque<Chunk> chunks_;
    std::span<char> buf_;
    IoHandler reader_;
    int polls_left_ = 0;
    boost::asio::steady_timer busy_timer_, pace_timer_, late_timer_;
    std::deque<Chunk> late_;  ///< late replies, each with the time it goes out
    bool late_timer_armed_ = false;
    bool busy_ = false;
    bool pacing_ = false;  ///< a real-time chunk's stamp is awaited
    std::vector<std::pair<std::string, std::int64_t>> owed_;  ///< replies held while busy
};

}  // namespace r2d::test
