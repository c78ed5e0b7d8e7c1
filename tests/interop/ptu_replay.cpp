#include "ptu_replay.hpp"

#include "wire_text.hpp"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <termios.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <limits>
#include <map>
#include <memory>
#include <optional>
#include <regex>
#include <set>
#include <sstream>
#include <stdexcept>
#include <thread>

namespace r2d::interop::ptu {

namespace {

using Clock = std::chrono::steady_clock;

std::string in_quotes(std::string_view bytes, std::size_t max_chars = 400) { return "\"" + printable(bytes, max_chars) + "\""; }

std::string errno_text() { return std::strerror(errno); }

// The host end of the link: a TCP socket or the pty's slave side, non-blocking.
class Link {
public:
    explicit Link(const Endpoint& e) : pty_(e.transport == Transport::pty) {
        if (pty_) open_pty(e.pty_path);
        else open_tcp(e.host, e.port);
    }
    ~Link() { ::close(fd_); }
    Link(const Link&) = delete;
    Link& operator=(const Link&) = delete;

    void write_all(std::string_view bytes) {
        std::size_t done = 0;
        while (done < bytes.size()) {
            const ssize_t n = send_or_write(bytes.substr(done));
            if (n > 0) {
                done += static_cast<std::size_t>(n);
            } else if (n < 0 && (errno == EAGAIN || errno == EINTR)) {
                pollfd p{fd_, POLLOUT, 0};
                ::poll(&p, 1, 100);
            } else {
                throw std::runtime_error("write failed: " + errno_text());
            }
        }
    }
    /// True when bytes (or the end of the stream) can be read before `until`.
    bool wait_readable(Clock::time_point until) {
        for (;;) {
            const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(until - Clock::now()).count();
            pollfd p{fd_, POLLIN, 0};
            const int r = ::poll(&p, 1, static_cast<int>(std::max<long long>(0, left)));
            if (r > 0) return true;
            if (r == 0 || (r < 0 && errno != EINTR)) return false;
        }
    }
    /// Up to `max` bytes that are there now ("" if none); sets eof() when the peer has gone.
    std::string read_now(std::size_t max) {
        std::string buf(std::max<std::size_t>(1, max), '\0');
        const ssize_t n = ::read(fd_, buf.data(), buf.size());
        if (n > 0) return buf.substr(0, static_cast<std::size_t>(n));
        if (n == 0 || (errno != EAGAIN && errno != EINTR)) eof_ = true;
        return {};
    }
    std::size_t available() {
        int n = 0;
        if (::ioctl(fd_, FIONREAD, &n) != 0) return 0;
        return static_cast<std::size_t>(std::max(0, n));
    }
    /// Discards what has arrived: tcflush on the pty, then whatever is still readable.
    std::string discard_input() {
        if (pty_) ::tcflush(fd_, TCIFLUSH);
        std::string gone;
        for (std::string chunk = read_now(4096); !chunk.empty(); chunk = read_now(4096)) gone += chunk;
        return gone;
    }
    [[nodiscard]] bool eof() const { return eof_; }

private:
    ssize_t send_or_write(std::string_view b) {
        return pty_ ? ::write(fd_, b.data(), b.size()) : ::send(fd_, b.data(), b.size(), MSG_NOSIGNAL);
    }
    void open_pty(const std::string& path) {
        fd_ = ::open(path.c_str(), O_RDWR | O_NOCTTY | O_NONBLOCK);
        if (fd_ < 0) throw std::runtime_error("cannot open " + path + ": " + errno_text());
        termios t{};
        if (::tcgetattr(fd_, &t) == 0) {
            ::cfmakeraw(&t);
            ::cfsetispeed(&t, B9600);
            ::cfsetospeed(&t, B9600);
            t.c_cflag |= CLOCAL | CREAD;
            ::tcsetattr(fd_, TCSANOW, &t);
        }
    }
    void open_tcp(const std::string& host, std::uint16_t port) {
        fd_ = ::socket(AF_INET, SOCK_STREAM, 0);
        if (fd_ < 0) throw std::runtime_error("socket: " + errno_text());
        sockaddr_in a{};
        a.sin_family = AF_INET;
        a.sin_port = htons(port);
        if (::inet_pton(AF_INET, host.c_str(), &a.sin_addr) != 1) throw std::runtime_error("not an IPv4 address: " + host);
        if (::connect(fd_, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0)
            throw std::runtime_error("cannot connect to " + host + ":" + std::to_string(port) + ": " + errno_text());
        const int one = 1;
        ::setsockopt(fd_, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
        ::fcntl(fd_, F_SETFL, ::fcntl(fd_, F_GETFL) | O_NONBLOCK);
    }

    bool pty_;
    int fd_ = -1;
    bool eof_ = false;
};

// Every write and read, with its time, grouped per step (consecutive reads of one step merge).
class Transcript {
public:
    explicit Transcript(Clock::time_point t0) : t0_(t0) {}
    void add(char dir, std::string_view bytes, int step) {
        if (bytes.empty()) return;
        if (!events_.empty() && events_.back().dir == dir && dir == '<' && events_.back().step == step) {
            events_.back().bytes += bytes;
            ++events_.back().reads;
            events_.back().last_ms = ms_now();
            return;
        }
        const double ms = ms_now();
        events_.push_back({ms, ms, dir, std::string(bytes), 1, step});
    }
    void note(std::string text, int step) {
        const double ms = ms_now();
        events_.push_back({ms, ms, '#', std::move(text), 0, step});
    }
    [[nodiscard]] std::string render(std::size_t last = std::numeric_limits<std::size_t>::max()) const {
        std::ostringstream out;
        const std::size_t from = events_.size() > last ? events_.size() - last : 0;
        for (std::size_t i = from; i < events_.size(); ++i) {
            const Event& e = events_[i];
            char t[32];
            std::snprintf(t, sizeof t, "%9.1f ms ", e.ms);
            out << "    " << t;
            if (e.dir == '#') out << "# " << e.bytes;
            else out << (e.dir == '>' ? "sent     " : e.dir == 'x' ? "flushed  " : "received ") << in_quotes(e.bytes, 2000);
            if (e.reads > 1) {
                std::snprintf(t, sizeof t, "%.1f", e.last_ms);
                out << " (" << e.reads << " reads, the last at " << t << " ms)";
            }
            out << '\n';
        }
        return out.str();
    }

private:
    struct Event {
        double ms;
        double last_ms;
        char dir;  // '>' sent, '<' received, 'x' flushed unread, '#' note
        std::string bytes;
        int reads;
        int step;
    };
    [[nodiscard]] double ms_now() const { return std::chrono::duration<double, std::milli>(Clock::now() - t0_).count(); }
    Clock::time_point t0_;
    std::vector<Event> events_;
};

// ---- values ---------------------------------------------------------------------------------

struct Parsed {
    std::optional<double> value;
    std::string why;  // when there is no value
};

const std::regex kPyFloat(R"(^[+-]?(([0-9]+(\.[0-9]*)?)|(\.[0-9]+))([eE][+-]?[0-9]+)?$)");
const std::regex kInteger(R"(^[+-]?[0-9]+$)");

std::string strip(std::string_view s, std::string_view set) {
    const auto a = s.find_first_not_of(set);
    if (a == std::string_view::npos) return {};
    return std::string(s.substr(a, s.find_last_not_of(set) - a + 1));
}

constexpr std::string_view kPyWhitespace = " \t\n\r\x0b\x0c";

Parsed py_number(std::string_view text, bool integral, const std::string& expr) {
    const std::string s = strip(text, kPyWhitespace);
    if (std::regex_match(s, integral ? kInteger : kPyFloat)) return {std::stod(s), {}};
    return {std::nullopt, std::string(integral ? "int(" : "float(") + in_quotes(text) + ") raises ValueError (" + expr + ")"};
}

Parsed py_split(const std::string& reply, std::size_t index, ValueRule rule) {
    std::istringstream in(reply);
    std::vector<std::string> words;
    for (std::string w; in >> w;) words.push_back(w);
    const std::string expr = "reply.split()[" + std::to_string(index) + "]";
    if (index >= words.size())
        return {std::nullopt, expr + " raises IndexError: the reply has " + std::to_string(words.size()) + " words"};
    if (rule == ValueRule::py_split_word) return {0.0, {}};
    return py_number(words[index], rule == ValueRule::py_split_int, expr);
}

Parsed digit_span(const std::string& r, bool integral) {
    const auto first = r.find_first_of("0123456789");
    if (first == std::string::npos) return {std::nullopt, "no digit in the reply: PTUFree then reads response_parts[2], which does not exist"};
    if (first == 0) return {std::nullopt, "the reply starts with a digit: PTUFree's response.at(-1) throws std::out_of_range"};
    const auto last = r.find_last_of("0123456789");
    const auto start = r[first - 1] == '-' ? first - 1 : first;
    const std::string span = r.substr(start, last - start + 1);
    if (std::regex_match(span, integral ? kInteger : kPyFloat)) return {std::stod(span), {}};
    return {std::nullopt, std::string("boost::lexical_cast<") + (integral ? "long" : "double") + ">(" + in_quotes(span) +
                              ") throws bad_lexical_cast (the span from the first to the last digit), uncaught in PTUFree"};
}

Parsed after_first(const std::string& r, ValueRule rule) {
    if (r.empty()) return {std::nullopt, "an empty reply: substr(1) throws"};
    const bool ros2 = rule == ValueRule::stod_after_first || rule == ValueRule::stoi_after_first;
    const bool integral = rule == ValueRule::stoi_after_first || rule == ValueRule::cast_int_after_first;
    std::string s = strip(std::string_view(r).substr(1), ros2 ? std::string_view(" \t\r\n") : kPyWhitespace);
    if (ros2) {
        if (s.empty()) s = "0";
        try {
            return {integral ? static_cast<double>(std::stoi(s)) : std::stod(s), {}};
        } catch (const std::exception&) {
            return {std::nullopt, std::string(integral ? "std::stoi(" : "std::stod(") + in_quotes(s) +
                                      ") throws: ROS prints 'Unable to parse' and takes 0"};
        }
    }
    if (std::regex_match(s, integral ? kInteger : kPyFloat)) return {std::stod(s), {}};
    return {std::nullopt, std::string("boost::lexical_cast<") + (integral ? "int" : "double") + ">(" + in_quotes(s) +
                              ") throws: ROS prints 'Unable to parse' and keeps an unset value"};
}

Parsed evaluate(ValueRule rule, std::size_t arg, const std::string& reply) {
    switch (rule) {
        case ValueRule::py_float:
        case ValueRule::py_int: {
            const std::string tail = arg < reply.size() ? reply.substr(arg) : std::string();
            return py_number(tail, rule == ValueRule::py_int, "reply[" + std::to_string(arg) + ":]");
        }
        case ValueRule::py_split_float:
        case ValueRule::py_split_int:
        case ValueRule::py_split_word: return py_split(reply, arg, rule);
        case ValueRule::digit_span_long: return digit_span(reply, true);
        case ValueRule::digit_span_double: return digit_span(reply, false);
        default: return after_first(reply, rule);
    }
}

std::string number_text(double v) {
    if (std::fabs(v) < 1e15 && v == std::floor(v)) return std::to_string(static_cast<long long>(v));
    char b[40];
    std::snprintf(b, sizeof b, "%.9g", v);
    return b;
}

const std::regex kVar(R"(\$\{\s*([A-Za-z_][A-Za-z0-9_]*)\s*(([+-])\s*([0-9]+(\.[0-9]+)?))?\s*\})");

// The player: one instance per replay.
class Player {
public:
    Player(const Conversation& c, const Endpoint& e, const PlayOptions& o)
        : conv_(c), endpoint_(e), options_(o), t0_(Clock::now()), transcript_(t0_) {}

    PlayResult run() {
        PlayResult result;
        for (std::size_t i = 0; i < conv_.steps.size(); ++i) {
            const Step& s = conv_.steps[i];
            if (!conditions_hold(s)) continue;
            step_ = static_cast<int>(i);
            ++result.steps_run;
            std::optional<std::string> why;
            try {
                why = run_step(s);
            } catch (const std::exception& e) {
                why = e.what();
            }
            if (why) {
                result.passed = false;
                result.failure = describe_failure(s, *why);
                break;
            }
        }
        link_.reset();
        result.transcript = transcript_.render();
        result.seconds = std::chrono::duration<double>(Clock::now() - t0_).count();
        return result;
    }

private:
    bool conditions_hold(const Step& s) const {
        for (const std::string& c : s.conditions) {
            if (c == "tcp" || c == "pty") {
                if (c != transport_name(endpoint_.transport)) return false;
            } else if (c[0] == '!') {
                if (flags_.count(c.substr(1)) != 0) return false;
            } else if (flags_.count(c) == 0) {
                return false;
            }
        }
        return true;
    }

    std::string describe_failure(const Step& s, const std::string& why) const {
        std::ostringstream out;
        out << conv_.name << ":" << s.line;
        if (s.body_line != 0) out << " (macro line " << s.body_line << ")";
        out << " [" << transport_name(endpoint_.transport) << "] " << s.text << "\n"
            << "  " << conv_.client << " would reject this: " << why << "\n"
            << "  source: " << s.source << "\n";
        if (have_read_) out << "  bytes of the last read: " << in_quotes(last_read_, 2000) << "\n";
        out << "  last exchanges:\n" << transcript_.render(12);
        return out.str();
    }

    std::optional<std::string> run_step(const Step& s);
    std::optional<std::string> run_read(const Step& s);
    std::optional<std::string> read_line(const Step& s, const std::string& eol);
    std::optional<std::string> read_framed(const Step& s);
    std::optional<std::string> check(const Step& s);
    std::optional<std::string> value(const Step& s);
    std::string transform(const Step& s);

    Link& link() {
        if (!link_) throw std::runtime_error("the link is not open (no 'connect' before this step)");
        return *link_;
    }
    Clock::time_point deadline(const Wait& w, Clock::time_point start) const {
        if (w.kind == Wait::Kind::unlimited) return start + options_.unlimited_cap;
        return (w.kind == Wait::Kind::idle ? Clock::now() : start) + w.limit;
    }
    std::string read_chunk(std::size_t max) {
        std::string c = link().read_now(max);
        transcript_.add('<', c, step_);
        return c;
    }
    std::string resolve(const std::string& text) const;
    double number(const std::string& text) const;
    void set_reply(std::string bytes) {
        last_read_ = bytes;
        reply_ = std::move(bytes);
        have_read_ = true;
    }

    const Conversation& conv_;
    Endpoint endpoint_;
    PlayOptions options_;
    Clock::time_point t0_;
    Transcript transcript_;
    std::unique_ptr<Link> link_;
    int step_ = 0;
    std::string reply_;
    std::string last_read_;
    bool have_read_ = false;
    std::string last_sent_;
    std::map<std::string, double> vars_;
    std::set<std::string> flags_;
};

std::string Player::resolve(const std::string& text) const {
    std::string out;
    auto begin = text.cbegin();
    for (std::sregex_iterator it(text.begin(), text.end(), kVar), end; it != end; ++it) {
        const std::smatch& m = *it;
        const auto v = vars_.find(m[1].str());
        if (v == vars_.end()) throw std::runtime_error("variable '" + m[1].str() + "' was not saved by an earlier step");
        double x = v->second;
        if (m[2].matched) x += (m[3].str() == "-" ? -1.0 : 1.0) * std::stod(m[4].str());
        out.append(begin, m[0].first);
        out += number_text(x);
        begin = m[0].second;
    }
    out.append(begin, text.cend());
    return out;
}

double Player::number(const std::string& text) const { return std::stod(resolve(text)); }

std::optional<std::string> Player::run_step(const Step& s) {
    switch (s.op) {
        case Op::connect:
            link_.reset();
            try {
                link_ = std::make_unique<Link>(endpoint_);
            } catch (const std::exception& e) {
                return std::string(e.what());
            }
            transcript_.note("connected", step_);
            return std::nullopt;
        case Op::close:
            link_.reset();
            transcript_.note("closed", step_);
            return std::nullopt;
        case Op::flush: transcript_.add('x', link().discard_input(), step_); return std::nullopt;
        case Op::sleep: std::this_thread::sleep_for(s.duration); return std::nullopt;
        case Op::send:
            last_sent_ = resolve(s.strings[0]);
            link().write_all(last_sent_);
            transcript_.add('>', last_sent_, step_);
            return std::nullopt;
        case Op::expect_nothing_waiting: {
            if (link().available() == 0) return std::nullopt;
            std::this_thread::sleep_for(std::chrono::milliseconds(20));
            set_reply(read_chunk(4096));
            return "bytes were waiting before the command: " + in_quotes(reply_);
        }
        case Op::value: return value(s);
        case Op::flag:
            if (reply_ == s.strings[0]) flags_.insert(s.flag_name);
            else flags_.erase(s.flag_name);
            return std::nullopt;
        case Op::read_line: case Op::read_n: case Op::read_once: case Op::read_framed: case Op::skip_lines_until:
            return run_read(s);
        case Op::cut_from: case Op::drop_sent: case Op::drop_tail: case Op::erase_first: case Op::strip_trailing:
        case Op::remove_all:
            reply_ = transform(s);
            return std::nullopt;
        default: return check(s);
    }
}

std::optional<std::string> Player::read_line(const Step& s, const std::string& eol) {
    const auto start = Clock::now();
    std::string got;
    for (;;) {
        if (!eol.empty() && got.size() >= eol.size() && got.compare(got.size() - eol.size(), eol.size(), eol) == 0) break;
        if (s.max_bytes != 0 && got.size() >= s.max_bytes) break;
        if (link().eof()) break;
        if (!link().wait_readable(deadline(s.wait, start))) {
            if (s.wait.kind != Wait::Kind::unlimited) break;
            set_reply(got);
            return "the client reads without a timeout and would still be waiting: no " + in_quotes(eol) + " within " +
                   std::to_string(options_.unlimited_cap.count()) + " ms";
        }
        got += read_chunk(1);  // one byte at a time, as the clients read a line
    }
    set_reply(got);
    return std::nullopt;
}

std::optional<std::string> Player::read_framed(const Step& s) {
    const std::string& first = s.strings[0];
    const std::string& last = s.strings[1];
    const auto framed = [&](const std::string& b) {
        return b.size() >= first.size() + last.size() && b.compare(0, first.size(), first) == 0 &&
               b.compare(b.size() - last.size(), last.size(), last) == 0;
    };
    const auto attempt = [&]() {
        const auto until = deadline(s.wait, Clock::now());
        std::string got;
        while (!framed(got) && !link().eof() && link().wait_readable(until)) got += read_chunk(4096);
        return got;
    };
    std::string got = attempt();
    std::string note;
    if (!framed(got) && conv_.retry_reconnect) {
        note = "; first attempt received " + in_quotes(got) + ", then the client closed, waited " +
               std::to_string(conv_.retry_reconnect->count()) + " ms, reconnected, flushed and sent " + in_quotes(last_sent_) +
               " again";
        transcript_.note("retry: close, wait, reconnect, flush, resend", step_);
        link_.reset();
        std::this_thread::sleep_for(*conv_.retry_reconnect);
        link_ = std::make_unique<Link>(endpoint_);
        transcript_.add('x', link().discard_input(), step_);
        link().write_all(last_sent_);
        transcript_.add('>', last_sent_, step_);
        got = attempt();
    }
    set_reply(got);
    if (!framed(got))
        return "no reply that starts with " + in_quotes(first) + " and ends with " + in_quotes(last) + " within " +
               std::to_string(s.wait.limit.count()) + " ms" + note;
    reply_ = got.substr(first.size(), got.size() - first.size() - last.size());
    return std::nullopt;
}

std::optional<std::string> Player::run_read(const Step& s) {
    if (s.op == Op::read_line) return read_line(s, s.strings[0]);
    if (s.op == Op::read_framed) return read_framed(s);
    if (s.op == Op::skip_lines_until) {
        for (std::size_t i = 0; i < s.max_lines; ++i) {
            if (auto why = read_line(s, "\n")) return why;
            if (reply_.find(s.strings[0]) != std::string::npos) break;
        }
        return std::nullopt;
    }
    const auto n = static_cast<std::size_t>(number(s.count));
    const auto start = Clock::now();
    std::string got;
    if (s.op == Op::read_once) {
        if (link().wait_readable(deadline(s.wait, start))) got = read_chunk(n);
    } else {
        while (got.size() < n && !link().eof() && link().wait_readable(deadline(s.wait, start)))
            got += read_chunk(n - got.size());
    }
    set_reply(got);
    return std::nullopt;
}

std::string Player::transform(const Step& s) {
    std::string r = reply_;
    switch (s.op) {
        case Op::cut_from:
            if (const auto at = r.find(s.strings[0]); at != std::string::npos) r.erase(0, at);
            break;
        case Op::drop_sent: r.erase(0, std::min(r.size(), last_sent_.size())); break;
        case Op::drop_tail: r.erase(r.size() - std::min(r.size(), static_cast<std::size_t>(number(s.count)))); break;
        case Op::erase_first:
            if (const auto at = r.find(s.strings[0]); at != std::string::npos) r.erase(at, s.strings[0].size());
            break;
        case Op::strip_trailing:
            while (!r.empty() && s.strings[0].find(r.back()) != std::string::npos) r.pop_back();
            break;
        default:  // remove_all
            for (const std::string& x : s.strings)
                for (auto at = r.find(x); !x.empty() && at != std::string::npos; at = r.find(x)) r.erase(at, x.size());
            break;
    }
    return r;
}

std::optional<std::string> Player::check(const Step& s) {
    const std::string r = "the reply " + in_quotes(reply_);
    const std::string want = s.strings.empty() ? std::string() : resolve(s.strings[0]);
    switch (s.op) {
        case Op::expect_eq:
            if (reply_ == want) return std::nullopt;
            return r + " is not " + in_quotes(want);
        case Op::expect_one_of: {
            std::string all;
            for (const std::string& x : s.strings) {
                if (reply_ == x) return std::nullopt;
                all += (all.empty() ? "" : ", ") + in_quotes(x);
            }
            return r + " is none of " + all;
        }
        case Op::expect_prefix:
            if (reply_.rfind(want, 0) == 0) return std::nullopt;
            return r + " does not start with " + in_quotes(want);
        case Op::expect_not_prefix:
            if (reply_.rfind(want, 0) != 0) return std::nullopt;
            return r + " starts with " + in_quotes(want) + " (the client takes it for a success)";
        case Op::expect_contains:
            if (reply_.find(want) != std::string::npos) return std::nullopt;
            return r + " does not contain " + in_quotes(want);
        case Op::expect_not_contains:
            if (reply_.find(want) == std::string::npos) return std::nullopt;
            return r + " contains " + in_quotes(want);
        default: {  // expect_min_len
            const auto n = static_cast<std::size_t>(number(s.count));
            if (reply_.size() >= n) return std::nullopt;
            return r + " has " + std::to_string(reply_.size()) + " bytes, fewer than " + std::to_string(n);
        }
    }
}

std::optional<std::string> Player::value(const Step& s) {
    const Parsed p = evaluate(s.rule, s.rule_arg, reply_);
    if (!p.value) return p.why;
    const double v = *p.value;
    if (!s.save_as.empty()) vars_[s.save_as] = v;
    const Compare& c = s.compare;
    if (c.op == Compare::Op::none) return std::nullopt;
    const double a = number(c.a);
    bool ok = false;
    std::string expected;
    switch (c.op) {
        case Compare::Op::eq: ok = v == a; expected = "== " + number_text(a); break;
        case Compare::Op::ne: ok = v != a; expected = "!= " + number_text(a); break;
        case Compare::Op::gt: ok = v > a; expected = "> " + number_text(a); break;
        case Compare::Op::ge: ok = v >= a; expected = ">= " + number_text(a); break;
        case Compare::Op::lt: ok = v < a; expected = "< " + number_text(a); break;
        case Compare::Op::le: ok = v <= a; expected = "<= " + number_text(a); break;
        default: {
            const double b = number(c.b);
            ok = (c.lower_closed ? v >= a : v > a) && (c.upper_closed ? v <= b : v < b);
            expected = std::string("in ") + (c.lower_closed ? "[" : "(") + number_text(a) + "," + number_text(b) +
                       (c.upper_closed ? "]" : ")");
        }
    }
    if (ok) return std::nullopt;
    return "the value " + number_text(v) + " read from " + in_quotes(reply_) + " is not " + expected;
}

}  // namespace

PlayResult play(const Conversation& conv, const Endpoint& endpoint, const PlayOptions& options) {
    return Player(conv, endpoint, options).run();
}

Endpoint parse_endpoint(std::string_view text) {
    Endpoint e;
    if (text.rfind("pty:", 0) == 0 && text.size() > 4) {
        e.transport = Transport::pty;
        e.pty_path = std::string(text.substr(4));
        return e;
    }
    const auto colon = text.rfind(':');
    if (text.rfind("tcp:", 0) == 0 && colon > 4 && colon + 1 < text.size()) {
        const std::string port(text.substr(colon + 1));
        if (std::all_of(port.begin(), port.end(), [](char c) { return c >= '0' && c <= '9'; }) && port.size() <= 5 &&
            std::stoul(port) <= 65535) {
            e.host = std::string(text.substr(4, colon - 4));
            e.port = static_cast<std::uint16_t>(std::stoul(port));
            return e;
        }
    }
    throw std::invalid_argument("expected tcp:HOST:PORT or pty:PATH, got '" + std::string(text) + "'");
}

std::string with_ptu_overrides(std::string_view toml, const std::vector<std::string>& overrides) {
    std::vector<std::string> lines;
    std::istringstream in{std::string(toml)};
    for (std::string l; std::getline(in, l);) lines.push_back(l);
    const auto is_table = [](const std::string& l) { return strip(l, " \t").rfind('[', 0) == 0; };
    const auto head = std::find_if(lines.begin(), lines.end(), [](const std::string& l) { return strip(l, " \t") == "[ptu]"; });
    if (head == lines.end()) throw std::invalid_argument("the configuration has no [ptu] table");
    std::size_t begin = static_cast<std::size_t>(head - lines.begin()) + 1;
    for (const std::string& kv : overrides) {
        const auto eq = kv.find('=');
        if (eq == std::string::npos) throw std::invalid_argument("override without '=': " + kv);
        const std::string key = strip(std::string_view(kv).substr(0, eq), " \t");
        const std::regex assigns("^\\s*" + key + "\\s*=.*$");
        std::size_t end = begin;
        while (end < lines.size() && !is_table(lines[end])) ++end;
        const auto it = std::find_if(lines.begin() + static_cast<long>(begin), lines.begin() + static_cast<long>(end),
                                     [&](const std::string& l) { return std::regex_match(l, assigns); });
        if (it != lines.begin() + static_cast<long>(end)) *it = kv;
        else lines.insert(lines.begin() + static_cast<long>(begin), kv);
    }
    std::string out;
    for (const std::string& l : lines) out += l + "\n";
    return out;
}

}  // namespace r2d::interop::ptu
