#include "r2d/sim/ptu_device.hpp"

#include "sim_time.hpp"

#include "r2d/common/units.hpp"
#include "r2d/ptu/reply_format.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>

namespace r2d::sim {

namespace fmt = ptu::reply;
using ptu::Axis;
using ptu::Command;

namespace {

/// Positions further than this outside a limit count as crossing it (floating-point slack
/// for a move that ends exactly on the limit).
constexpr double kLimitSlackCounts = 1e-6;
/// Motions older than this (before the current one) are forgotten.
constexpr std::int64_t kHistoryNs = 20'000'000'000;

double step_factor(ptu::StepMode m) {
    switch (m) {
        case ptu::StepMode::full: return 8.0;
        case ptu::StepMode::half: return 4.0;
        case ptu::StepMode::quarter: return 2.0;
        case ptu::StepMode::eighth:
        case ptu::StepMode::automatic: break;
    }
    return 1.0;
}

}  // namespace

double PtuAxisConfig::arcsec_per_position() const { return eighth_arcsec * step_factor(step_mode); }

namespace {

std::string upper(std::string_view s) {
    std::string u(s);
    for (char& c : u)
        if (c >= 'a' && c <= 'z') c = static_cast<char>(c - 'a' + 'A');
    return u;
}

double sgn(double x) { return x > 0 ? 1.0 : (x < 0 ? -1.0 : 0.0); }

std::int64_t to_ns(double s) { return static_cast<std::int64_t>(std::llround(s * 1e9)); }

/// Smallest tau in (0, dur] where p + v tau + a tau^2 / 2 reaches `b` from the inside.
std::optional<double> first_reach(double p, double v, double a, double dur, double b) {
    const double c = p - b;
    std::optional<double> best;
    const auto consider = [&](double tau) {
        if (tau > 1e-12 && tau <= dur && (!best || tau < *best)) best = tau;
    };
    if (a == 0.0) {
        if (v != 0.0) consider(-c / v);
    } else {
        const double disc = v * v - 2.0 * a * c;
        if (disc >= 0.0) {
            const double r = std::sqrt(disc);
            consider((-v - r) / a);
            consider((-v + r) / a);
        }
    }
    return best;
}

}  // namespace

std::string_view to_string(PtuTcpReplies m) noexcept { return m == PtuTcpReplies::whole ? "whole" : "paced"; }

std::string_view to_string(PtuBannerOn m) noexcept {
    switch (m) {
        case PtuBannerOn::every_connect: return "every_connect";
        case PtuBannerOn::first_connect: return "first_connect";
        case PtuBannerOn::never: return "never";
    }
    return "?";
}

std::string_view to_string(PtuSpeedDelta m) noexcept { return m == PtuSpeedDelta::desired ? "desired" : "current"; }

std::string_view to_string(PtuWrapMode m) noexcept {
    switch (m) {
        case PtuWrapMode::unbounded: return "unbounded";
        case PtuWrapMode::modulo: return "modulo";
        case PtuWrapMode::symmetric: return "symmetric";
        case PtuWrapMode::int16: return "int16";
    }
    return "?";
}

// ---- motion ---------------------------------------------------------------------------------

PtuAxisSample PtuDevice::Motion::at(std::int64_t t_ns) const {
    const double dt = std::max(0.0, static_cast<double>(t_ns - t0_ns) * 1e-9);
    const Phase* ph = &phases.front();
    for (const Phase& p : phases) {
        if (p.t_s <= dt) ph = &p;
        else break;
    }
    const double tau = dt - ph->t_s;
    return {ph->p + ph->v * tau + 0.5 * ph->a * tau * tau, ph->v + ph->a * tau};
}

std::optional<std::int64_t> PtuDevice::Motion::end_ns() const {
    if (phases.back().v != 0.0) return std::nullopt;
    return t0_ns + to_ns(phases.back().t_s);
}

PtuDevice::Motion PtuDevice::plan_move(std::int64_t t0_ns, double p0, double v0, double target, double speed,
                                       double accel, double base) {
    Motion m;
    m.t0_ns = t0_ns;
    m.phases.clear();
    double t = 0.0, p = p0, v = v0;
    const auto push = [&](double dur, double a) {
        if (dur <= 0.0) return;
        m.phases.push_back({t, p, v, a});
        p += v * dur + 0.5 * a * dur * dur;
        v += a * dur;
        t += dur;
    };
    const double A = accel > 0.0 ? accel : 1.0;
    const double V = std::max(speed, 0.0);
    const double B = std::clamp(base, 0.0, V);
    double d = target - p;
    // Moving away from the target, or too fast to stop before it: stop first, then come back.
    if (v != 0.0 && (v * d < 0.0 || d == 0.0 || v * v / (2.0 * A) > std::abs(d) + 1e-9)) {
        push(std::abs(v) / A, -sgn(v) * A);
        v = 0.0;
        d = target - p;
    }
    if (std::abs(d) < 1e-9 || V <= 0.0) {
        m.phases.push_back({t, V <= 0.0 ? p : target, 0.0, 0.0});
        return m;
    }
    const double s = sgn(d), D = std::abs(d);
    double u = std::abs(v);
    if (u < B) {
        u = B;  // the base speed is reached at once
        v = s * B;
    }
    if (u > V) {
        const double d1 = (u * u - V * V) / (2.0 * A), d3 = (V * V - B * B) / (2.0 * A);
        const double d2 = std::max(0.0, D - d1 - d3);
        push((u - V) / A, -s * A);
        v = s * V;
        if (V > 0.0) push(d2 / V, 0.0);
        push((V - B) / A, -s * A);
    } else {
        const double w = std::min(std::sqrt(A * D + 0.5 * (u * u + B * B)), V);
        const double d1 = (w * w - u * u) / (2.0 * A), d3 = (w * w - B * B) / (2.0 * A);
        const double d2 = std::max(0.0, D - d1 - d3);
        push((w - u) / A, s * A);
        v = s * w;
        push(d2 / w, 0.0);
        push((w - B) / A, -s * A);
    }
    m.phases.push_back({t, target, 0.0, 0.0});
    return m;
}

PtuDevice::Motion PtuDevice::plan_velocity(std::int64_t t0_ns, double p0, double v0, double velocity,
                                           double accel) {
    Motion m;
    m.t0_ns = t0_ns;
    m.phases.clear();
    const double A = accel > 0.0 ? accel : 1.0;
    const double dur = std::abs(velocity - v0) / A;
    double t = 0.0, p = p0;
    if (dur > 0.0) {
        const double a = sgn(velocity - v0) * A;
        m.phases.push_back({0.0, p0, v0, a});
        p += v0 * dur + 0.5 * a * dur * dur;
        t = dur;
    }
    m.phases.push_back({t, p, velocity, 0.0});
    return m;
}

// ---- construction and I/O -------------------------------------------------------------------

PtuDevice::PtuDevice(PtuConfig config, std::int64_t power_up_ns)
    : config_(std::move(config)), rng_(config_.seed) {
    const double byte_ns = 10.0e9 / (config_.baud > 0.0 ? config_.baud : 9600.0);
    tx_serial_.byte_ns = byte_ns;
    tx_tcp_.byte_ns = config_.tcp_replies == PtuTcpReplies::paced ? byte_ns : 0.0;
    pan_.cfg = config_.pan;
    tilt_.cfg = config_.tilt;
    for (AxisState* a : {&pan_, &tilt_}) {
        Motion still;
        still.t0_ns = power_up_ns;
        a->history.push_back(still);
        a->arcsec.push_back(a->cfg.eighth_arcsec * step_factor(a->cfg.step_mode));
    }
    serial_modes_ = {config_.echo, config_.feedback};
    tcp_modes_ = {config_.tcp_echo, config_.tcp_feedback};
    limits_ = config_.limits;
    tx_serial_.free_ns = tx_tcp_.free_ns = static_cast<double>(power_up_ns);
    last_now_ns_ = power_up_ns;
}

double PtuDevice::uniform01() { return static_cast<double>(rng_() >> 11) * 0x1.0p-53; }

void PtuDevice::receive(std::string_view bytes, std::int64_t now_ns, PtuLink from) {
    advance(now_ns);
    if (unplugged_) return;
    LinkInput& in = input(from);
    for (const char c : bytes) {
        if (c == ' ' || c == '\r' || c == '\n') {
            if (in.discarding) {
                in.discarding = false;
                ++counters_.input_discarded;
                continue;
            }
            if (in.text.empty()) continue;
            if (now_ns < stall_until_ns_) {
                ++counters_.commands_ignored;
                in.text.clear();
                continue;
            }
            Token t;
            t.text = std::move(in.text);
            in.text.clear();
            t.delimiter = c;
            t.link = from;
            double latency_ms = config_.latency_ms;
            if (config_.latency_jitter_ms > 0.0) latency_ms += (2.0 * uniform01() - 1.0) * config_.latency_jitter_ms;
            t.exec_ns = now_ns + to_ns(std::max(0.0, latency_ms) * 1e-3);
            if (!pending_.empty()) t.exec_ns = std::max(t.exec_ns, pending_.back().exec_ns);
            pending_.push_back(std::move(t));
        } else if (!in.discarding) {
            if (in.text.size() >= kMaxTokenBytes) {
                in.text.clear();
                in.discarding = true;
            } else {
                in.text += c;
            }
        }
    }
    advance(now_ns);
}

void PtuDevice::send(std::string_view bytes, std::int64_t at_ns, PtuLink link) {
    if (unplugged_ || bytes.empty()) return;
    TxLane& l = lane(link);
    double start = std::max(static_cast<double>(at_ns), l.free_ns);
    if (at_ns < stall_until_ns_) start = std::max(start, static_cast<double>(stall_until_ns_));
    for (const char c : bytes) {
        start += l.byte_ns;
        l.bytes.push_back({c, static_cast<std::int64_t>(std::llround(start)), link});
    }
    l.free_ns = start;
}

void PtuDevice::send_unsolicited(std::string_view bytes, std::int64_t at_ns) {
    send(bytes, at_ns, PtuLink::serial);
    send(bytes, at_ns, PtuLink::tcp);
}

std::vector<PtuChunk> PtuDevice::poll(std::int64_t now_ns) {
    advance(now_ns);
    std::vector<PtuChunk> out;
    const auto take_bytes = [&](std::int64_t until_ns) {
        for (TxLane* l : {&tx_serial_, &tx_tcp_}) {
            PtuChunk c;
            while (!l->bytes.empty() && l->bytes.front().done_ns <= until_ns) {
                const TxByte& b = l->bytes.front();
                if (!c.bytes.empty() && c.link != b.link) {
                    out.push_back(std::move(c));
                    c = PtuChunk{};
                }
                c.link = b.link;
                c.bytes += b.c;
                c.emit_ns = b.done_ns;
                l->bytes.pop_front();
            }
            if (!c.bytes.empty()) out.push_back(std::move(c));
        }
    };
    std::size_t i = 0;
    for (; i < events_out_.size() && events_out_[i].emit_ns <= now_ns; ++i) {
        take_bytes(events_out_[i].emit_ns);
        out.push_back(events_out_[i]);
    }
    events_out_.erase(events_out_.begin(), events_out_.begin() + static_cast<std::ptrdiff_t>(i));
    take_bytes(now_ns);
    for (AxisState* a : {&pan_, &tilt_}) {
        while (a->history.size() > 1 && a->history[1].t0_ns < now_ns - kHistoryNs) {
            a->history.pop_front();
            a->arcsec.pop_front();
        }
    }
    return out;
}

std::optional<std::int64_t> PtuDevice::next_event_ns() const {
    std::int64_t best = kNeverNs;
    for (const TxLane* l : {&tx_serial_, &tx_tcp_})
        if (!l->bytes.empty()) best = std::min(best, l->bytes.front().done_ns);
    if (!pending_.empty()) best = std::min(best, std::max(pending_.front().exec_ns, busy_until_ns_));
    for (const AxisState* a : {&pan_, &tilt_})
        if (a->limit_hit_ns) best = std::min(best, *a->limit_hit_ns);
    if (unplugged_) best = std::min(best, replug_ns_);
    if (!events_out_.empty()) best = std::min(best, events_out_.front().emit_ns);
    if (best == kNeverNs) return std::nullopt;
    return best;
}

void PtuDevice::advance(std::int64_t now_ns) {
    while (true) {
        std::int64_t best = kNeverNs;
        int which = -1;
        if (!pending_.empty()) {
            best = std::max(pending_.front().exec_ns, busy_until_ns_);
            which = 0;
        }
        for (int k = 0; k < 2; ++k) {
            const AxisState& a = k == 0 ? pan_ : tilt_;
            if (a.limit_hit_ns && *a.limit_hit_ns < best) {
                best = *a.limit_hit_ns;
                which = 1 + k;
            }
        }
        if (unplugged_ && replug_ns_ < best) {
            best = replug_ns_;
            which = 3;
        }
        if (which < 0 || best > now_ns) break;
        if (which == 0) {
            const Token t = std::move(pending_.front());
            pending_.pop_front();
            execute(t, best);
        } else if (which == 3) {
            unplugged_ = false;
            tx_serial_.free_ns = tx_tcp_.free_ns = static_cast<double>(best);
            events_out_.push_back({PtuChunkKind::replug, PtuLink::both, best, {}});
        } else {
            const Axis ax = which == 1 ? Axis::pan : Axis::tilt;
            AxisState& a = axis(ax);
            Motion still;
            still.t0_ns = best;
            still.phases = {Phase{0.0, static_cast<double>(a.limit_hit_bound), 0.0, 0.0}};
            a.limit_hit_ns.reset();
            a.target = static_cast<double>(a.limit_hit_bound);
            a.velocity_cmd = 0;
            if (a.history.back().t0_ns == best) {
                a.history.back() = still;
            } else {
                a.history.push_back(still);
                a.arcsec.push_back(a.arcsec.back());
            }
            ++counters_.limit_events;
            send_unsolicited(fmt::limit_event_line(ax), best);
        }
    }
    last_now_ns_ = std::max(last_now_ns_, now_ns);
}

void PtuDevice::connect(std::int64_t now_ns) {
    advance(now_ns);
    const bool first = !banner_sent_;
    banner_sent_ = true;
    if (config_.banner_on == PtuBannerOn::every_connect || (first && config_.banner_on == PtuBannerOn::first_connect))
        send(config_.banner, now_ns, PtuLink::tcp);
}

void PtuDevice::serial_attached(std::int64_t now_ns) {
    advance(now_ns);
    // Without a delay the text went out while the port was being made: nobody can have it.
    if (config_.power_up_text_delay_ms <= 0.0) return;
    send(config_.power_up_text, now_ns + to_ns(config_.power_up_text_delay_ms * 1e-3), PtuLink::serial);
}

void PtuDevice::disconnect(std::int64_t now_ns) {
    advance(now_ns);
    tcp_input_ = {};
    std::erase_if(pending_, [](const Token& t) { return t.link == PtuLink::tcp; });
    tx_tcp_.bytes.clear();
    tx_tcp_.free_ns = static_cast<double>(now_ns);
}

// ---- faults ---------------------------------------------------------------------------------

void PtuDevice::set_lost_reply_rate(double fraction) { lost_rate_ = std::clamp(fraction, 0.0, 1.0); }

void PtuDevice::delay_replies(std::uint32_t count, std::int64_t delay_ms) {
    late_left_ = count;
    late_delay_ns_ = std::max<std::int64_t>(delay_ms, 0) * 1'000'000;
}

void PtuDevice::inject_garbage(std::size_t n, std::int64_t now_ns) {
    advance(now_ns);
    std::string bytes;
    bytes.reserve(n + 2);
    for (std::size_t i = 0; i < n; ++i) {
        auto b = static_cast<unsigned>(rng_() % 255u);
        if (b >= '\n') ++b;  // never LF, so the burst is one line
        bytes += static_cast<char>(b);
    }
    bytes += "\r\n";
    if (!unplugged_) counters_.garbage_bytes += bytes.size();
    send_unsolicited(bytes, now_ns);
}

void PtuDevice::stall(std::int64_t duration_ms, std::int64_t now_ns) {
    advance(now_ns);
    ++counters_.stalls;
    stall_until_ns_ = std::max(stall_until_ns_, now_ns + duration_ms * 1'000'000);
    retime_after_stall(tx_serial_, now_ns);
    retime_after_stall(tx_tcp_, now_ns);
}

void PtuDevice::retime_after_stall(TxLane& l, std::int64_t now_ns) {
    double s = static_cast<double>(stall_until_ns_);
    bool moved = false;
    for (TxByte& b : l.bytes) {
        if (b.done_ns <= now_ns) continue;
        s += l.byte_ns;
        b.done_ns = static_cast<std::int64_t>(std::llround(s));
        moved = true;
    }
    if (moved) l.free_ns = s;
}

void PtuDevice::unplug(std::int64_t duration_ms, std::int64_t now_ns) {
    advance(now_ns);
    if (unplugged_) return;
    ++counters_.unplugs;
    for (TxLane* l : {&tx_serial_, &tx_tcp_})
        while (!l->bytes.empty() && l->bytes.back().done_ns > now_ns) l->bytes.pop_back();
    serial_input_ = {};
    tcp_input_ = {};
    pending_.clear();
    unplugged_ = true;
    replug_ns_ = now_ns + std::max<std::int64_t>(duration_ms, 0) * 1'000'000;
    events_out_.push_back({PtuChunkKind::unplug, PtuLink::both, now_ns, {}});
}

void PtuDevice::limit_event(Axis ax, std::int64_t now_ns) {
    advance(now_ns);
    if (unplugged_) return;
    ++counters_.limit_events;
    send_unsolicited(fmt::limit_event_line(ax), now_ns);
}

void PtuDevice::clear_faults(std::int64_t now_ns) {
    advance(now_ns);
    lost_rate_ = 0.0;
    late_left_ = 0;
    stall_until_ns_ = std::min(stall_until_ns_, now_ns);
}

// ---- the motion model -----------------------------------------------------------------------

PtuAxisSample PtuDevice::sample(Axis ax, std::int64_t t_ns) const {
    const AxisState& a = axis(ax);
    for (std::size_t i = a.history.size(); i-- > 0;)
        if (a.history[i].t0_ns <= t_ns) return a.history[i].at(t_ns);
    return a.history.front().at(t_ns);
}

double PtuDevice::pan_rad_at(std::int64_t t_ns) const {
    const AxisState& a = pan_;
    std::size_t i = a.history.size();
    while (i-- > 1)
        if (a.history[i].t0_ns <= t_ns) break;
    return units::arcsec_to_rad(a.history[i].at(t_ns).counts * a.arcsec[i]);
}

double PtuDevice::tilt_rad_at(std::int64_t t_ns) const {
    const AxisState& a = tilt_;
    std::size_t i = a.history.size();
    while (i-- > 1)
        if (a.history[i].t0_ns <= t_ns) break;
    return units::arcsec_to_rad(a.history[i].at(t_ns).counts * a.arcsec[i]);
}

double PtuDevice::resolution_arcsec(Axis ax) const { return axis(ax).arcsec.back(); }

double PtuDevice::turn_counts() const { return std::round(1296000.0 / resolution_arcsec(Axis::pan)); }

std::int64_t PtuDevice::wrap(double counts) const {
    const double q = config_.encoder_quantum_counts > 0.0 ? config_.encoder_quantum_counts : 1.0;
    auto c = static_cast<std::int64_t>(std::llround(std::round(counts / q) * q));
    if (!continuous_) return c;
    const auto turn = static_cast<std::int64_t>(turn_counts());
    switch (config_.wrap) {
        case PtuWrapMode::unbounded: return c;
        case PtuWrapMode::modulo: return ((c % turn) + turn) % turn;
        case PtuWrapMode::symmetric: {
            std::int64_t m = ((c % turn) + turn) % turn;
            if (m >= turn / 2) m -= turn;
            return m;
        }
        case PtuWrapMode::int16: return static_cast<std::int16_t>(static_cast<std::uint16_t>(c & 0xFFFF));
    }
    return c;
}

std::int64_t PtuDevice::reported_position(Axis ax, std::int64_t t_ns) const {
    const double c = sample(ax, t_ns).counts;
    if (ax == Axis::tilt) {
        const double q = config_.encoder_quantum_counts > 0.0 ? config_.encoder_quantum_counts : 1.0;
        return static_cast<std::int64_t>(std::llround(std::round(c / q) * q));
    }
    return wrap(c);
}

bool PtuDevice::limits_apply(Axis ax) const {
    if (limits_ == ptu::LimitMode::disabled) return false;
    if (ax == Axis::pan && continuous_ && !config_.pce_enforces_pan_limits) return false;
    return true;
}
std::int64_t PtuDevice::min_bound(Axis ax) const {
    const AxisState& a = axis(ax);
    return limits_ == ptu::LimitMode::user ? a.cfg.user_min_counts : a.cfg.min_counts;
}
std::int64_t PtuDevice::max_bound(Axis ax) const {
    const AxisState& a = axis(ax);
    return limits_ == ptu::LimitMode::user ? a.cfg.user_max_counts : a.cfg.max_counts;
}

void PtuDevice::set_motion(Axis ax, Motion m) {
    AxisState& a = axis(ax);
    if (a.history.back().t0_ns == m.t0_ns) {
        a.history.back() = std::move(m);
    } else {
        a.history.push_back(std::move(m));
        a.arcsec.push_back(a.arcsec.back());
    }
    a.limit_hit_ns.reset();
    if (!limits_apply(ax)) return;
    // The first outward crossing of a limit from inside it stops the axis there with !P / !T.
    const Motion& cur = a.history.back();
    const double lo = static_cast<double>(min_bound(ax)) - kLimitSlackCounts;
    const double hi = static_cast<double>(max_bound(ax)) + kLimitSlackCounts;
    const double p0 = cur.phases.front().p;
    if (p0 < lo || p0 > hi) return;
    for (std::size_t i = 0; i < cur.phases.size(); ++i) {
        const Phase& ph = cur.phases[i];
        const double dur = i + 1 < cur.phases.size() ? cur.phases[i + 1].t_s - ph.t_s
                                                      : std::numeric_limits<double>::infinity();
        const auto up = first_reach(ph.p, ph.v, ph.a, dur, hi);
        const auto down = first_reach(ph.p, ph.v, ph.a, dur, lo);
        if (!up && !down) continue;
        const bool upper_first = up && (!down || *up < *down);
        a.limit_hit_ns = cur.t0_ns + to_ns(ph.t_s + (upper_first ? *up : *down));
        a.limit_hit_bound = upper_first ? max_bound(ax) : min_bound(ax);
        return;
    }
}

void PtuDevice::replan(Axis ax, std::int64_t now_ns) {
    AxisState& a = axis(ax);
    const PtuAxisSample s = sample(ax, now_ns);
    const double base = static_cast<double>(std::min(a.cfg.base_speed, a.cfg.speed));
    set_motion(ax, plan_move(now_ns, s.counts, s.velocity_pos_per_s, a.target, static_cast<double>(a.cfg.speed),
                             static_cast<double>(a.cfg.acceleration), base));
}

void PtuDevice::halt(Axis ax, std::int64_t now_ns) {
    AxisState& a = axis(ax);
    const PtuAxisSample s = sample(ax, now_ns);
    Motion m = plan_velocity(now_ns, s.counts, s.velocity_pos_per_s, 0.0, static_cast<double>(a.cfg.acceleration));
    a.target = m.at(kNeverNs / 2).counts;
    a.velocity_cmd = 0;
    a.slaved_target.reset();
    set_motion(ax, std::move(m));
}

std::string PtuDevice::move_to(Axis ax, double target, std::int64_t now_ns) {
    AxisState& a = axis(ax);
    if (limits_apply(ax)) {
        if (target > static_cast<double>(max_bound(ax))) return fmt::max_position_error(ax, max_bound(ax));
        if (target < static_cast<double>(min_bound(ax))) return fmt::min_position_error(ax, min_bound(ax));
    }
    if (slaved_) {
        a.slaved_target = target;
        return {};
    }
    a.target = target;
    a.velocity_cmd = 0;
    replan(ax, now_ns);
    return {};
}

std::string PtuDevice::set_speed(Axis ax, std::int64_t value, std::int64_t now_ns) {
    AxisState& a = axis(ax);
    if (control_ == ptu::ControlMode::velocity) {
        const std::int64_t mag = value < 0 ? -value : value;
        if (mag > a.cfg.upper_speed) return fmt::max_speed_error(ax, a.cfg.upper_speed);
        if (mag != 0 && mag < a.cfg.lower_speed) return fmt::min_speed_error(a.cfg.lower_speed);
        a.velocity_cmd = value;
        const PtuAxisSample s = sample(ax, now_ns);
        set_motion(ax, plan_velocity(now_ns, s.counts, s.velocity_pos_per_s, static_cast<double>(value),
                                     static_cast<double>(a.cfg.acceleration)));
        a.target = s.counts;
        return {};
    }
    if (value > a.cfg.upper_speed) return fmt::max_speed_error(ax, a.cfg.upper_speed);
    if (value < a.cfg.lower_speed) return fmt::min_speed_error(a.cfg.lower_speed);
    a.cfg.speed = value;
    // PS applies on the fly: a move in progress continues at the new speed.
    const Motion& cur = a.history.back();
    if (!cur.end_ns() || *cur.end_ns() > now_ns) replan(ax, now_ns);
    return {};
}

void PtuDevice::set_step_mode(Axis ax, ptu::StepMode mode, std::int64_t now_ns) {
    AxisState& a = axis(ax);
    const double k = step_factor(a.cfg.step_mode) / step_factor(mode);
    const PtuAxisSample s = sample(ax, now_ns);
    const auto scale = [k](std::int64_t& v) { v = static_cast<std::int64_t>(std::llround(static_cast<double>(v) * k)); };
    for (std::int64_t* v : {&a.cfg.min_counts, &a.cfg.max_counts, &a.cfg.user_min_counts, &a.cfg.user_max_counts,
                            &a.cfg.upper_speed, &a.cfg.lower_speed, &a.cfg.speed, &a.cfg.acceleration,
                            &a.cfg.base_speed, &a.cfg.reset_speed})
        scale(*v);
    a.cfg.step_mode = mode;
    // The axis stops where it is (the manual asks for a reset after a step-mode change).
    Motion still;
    still.t0_ns = now_ns;
    still.phases = {Phase{0.0, s.counts * k, 0.0, 0.0}};
    a.target = s.counts * k;
    a.velocity_cmd = 0;
    a.slaved_target.reset();
    a.history.push_back(still);
    a.arcsec.push_back(a.cfg.eighth_arcsec * step_factor(mode));
    a.limit_hit_ns.reset();
}

std::int64_t PtuDevice::motion_end_ns(std::int64_t now_ns) const {
    std::int64_t end = now_ns;
    for (const AxisState* a : {&pan_, &tilt_}) {
        std::optional<std::int64_t> e = a->history.back().end_ns();
        if (a->limit_hit_ns) e = e ? std::min(*e, *a->limit_hit_ns) : *a->limit_hit_ns;
        if (e) end = std::max(end, *e);
    }
    return end;
}

namespace {

/// Appends `next` (which starts when `m` has come to rest, or later) to `m`: `m` rests until then.
void append_motion(PtuDevice::Motion& m, const PtuDevice::Motion& next) {
    const double offset_s = static_cast<double>(next.t0_ns - m.t0_ns) * 1e-9;
    for (PtuDevice::Phase ph : next.phases) {
        ph.t_s += offset_s;
        m.phases.push_back(ph);
    }
}

}  // namespace

std::int64_t PtuDevice::home(Axis ax, std::int64_t now_ns, std::int64_t start_ns) {
    AxisState& a = axis(ax);
    const PtuAxisSample s = sample(ax, now_ns);
    double home = 0.0;
    if (ax == Axis::pan && continuous_ && config_.wrap != PtuWrapMode::unbounded)
        home = std::round(s.counts / turn_counts()) * turn_counts();
    double index = home + static_cast<double>(a.cfg.reset_seek_counts);
    if (limits_apply(ax)) index = std::clamp(index, static_cast<double>(min_bound(ax)), static_cast<double>(max_bound(ax)));
    const auto accel = static_cast<double>(a.cfg.acceleration);
    const auto speed = static_cast<double>(std::max<std::int64_t>(a.cfg.reset_speed, 1));
    // Until its turn (R homes tilt first), the axis comes to rest where it is.
    Motion m = plan_velocity(now_ns, s.counts, s.velocity_pos_per_s, 0.0, accel);
    const std::int64_t seek_ns = std::max(start_ns, *m.end_ns());
    const Motion seek = plan_move(seek_ns, m.at(seek_ns).counts, 0.0, index, speed, accel, 0.0);
    append_motion(m, seek);
    append_motion(m, plan_move(*seek.end_ns(), index, 0.0, home, speed, accel, 0.0));
    a.target = home;
    a.velocity_cmd = 0;
    a.slaved_target.reset();
    set_motion(ax, std::move(m));
    return *a.history.back().end_ns();
}

std::int64_t PtuDevice::reset(ptu::ResetTarget target, std::int64_t now_ns) {
    switch (target) {
        case ptu::ResetTarget::pan: return home(Axis::pan, now_ns, now_ns);
        case ptu::ResetTarget::tilt: return home(Axis::tilt, now_ns, now_ns);
        case ptu::ResetTarget::both_at_once:
            return std::max(home(Axis::tilt, now_ns, now_ns), home(Axis::pan, now_ns, now_ns));
        case ptu::ResetTarget::both: break;
    }
    const std::int64_t tilt_done_ns = home(Axis::tilt, now_ns, now_ns);
    return home(Axis::pan, now_ns, tilt_done_ns);
}

std::string PtuDevice::respond_b(std::string_view u, std::int64_t now_ns, ptu::Feedback fb) {
    (void)fb;  // no verbose wording is known: both modes answer the four numbers
    if (u == "B") {
        const auto speed = [&](Axis x) {
            return control_ == ptu::ControlMode::velocity ? axis(x).velocity_cmd : axis(x).cfg.speed;
        };
        return fmt::value_line(std::to_string(reported_position(Axis::pan, now_ns)) + "," +
                               std::to_string(reported_position(Axis::tilt, now_ns)) + "," +
                               std::to_string(speed(Axis::pan)) + "," + std::to_string(speed(Axis::tilt)));
    }
    // Exactly four signed integers separated by commas.
    std::array<std::int64_t, 4> v{};
    std::size_t field = 0, pos = 1;
    for (bool last = false; !last; ++field) {
        const std::size_t comma = u.find(',', pos);
        last = comma == std::string_view::npos;
        const ptu::Request parsed = ptu::parse_request("PP" + std::string(u.substr(pos, last ? u.npos : comma - pos)));
        if (field >= v.size() || parsed.command != Command::pp || !parsed.argument)
            return fmt::error_line(fmt::illegal_argument());
        v[field] = *parsed.argument;
        pos = comma + 1;
    }
    if (field != v.size()) return fmt::error_line(fmt::illegal_argument());
    // Everything is checked before anything changes: a refused B moves nothing.
    for (const Axis x : {Axis::pan, Axis::tilt}) {
        const PtuAxisConfig& c = axis(x).cfg;
        const std::int64_t speed = v[x == Axis::pan ? 2 : 3];
        if (speed > c.upper_speed) return fmt::error_line(fmt::max_speed_error(x, c.upper_speed));
        if (speed < c.lower_speed) return fmt::error_line(fmt::min_speed_error(c.lower_speed));
        const std::int64_t p = v[x == Axis::pan ? 0 : 1];
        if (!limits_apply(x)) continue;
        if (p > max_bound(x)) return fmt::error_line(fmt::max_position_error(x, max_bound(x)));
        if (p < min_bound(x)) return fmt::error_line(fmt::min_position_error(x, min_bound(x)));
    }
    for (const Axis x : {Axis::pan, Axis::tilt}) {
        axis(x).cfg.speed = v[x == Axis::pan ? 2 : 3];
        const std::string error = set_position(x, v[x == Axis::pan ? 0 : 1], now_ns);
        if (!error.empty()) return fmt::error_line(error);
    }
    return fmt::ok_line();
}

std::string PtuDevice::set_position(Axis ax, std::int64_t arg, std::int64_t now_ns) {
    if (!(ax == Axis::pan && continuous_ && config_.wrap != PtuWrapMode::unbounded))
        return move_to(ax, static_cast<double>(arg), now_ns);
    if (limits_apply(ax)) {
        if (arg > max_bound(ax)) return fmt::max_position_error(ax, max_bound(ax));
        if (arg < min_bound(ax)) return fmt::min_position_error(ax, min_bound(ax));
    }
    // The count wraps: go the short way to the position that reads `arg`.
    AxisState& a = axis(ax);
    const double period = config_.wrap == PtuWrapMode::int16 ? 65536.0 : turn_counts();
    const double cur = sample(ax, now_ns).counts;
    const double reads = static_cast<double>(wrap(cur)) + (cur - std::round(cur));
    double delta = std::fmod(static_cast<double>(arg) - reads, period);
    if (delta >= period / 2) delta -= period;
    if (delta < -period / 2) delta += period;
    if (slaved_) {
        a.slaved_target = cur + delta;
        return {};
    }
    a.target = cur + delta;
    a.velocity_cmd = 0;
    replan(ax, now_ns);
    return {};
}

// ---- commands -------------------------------------------------------------------------------

void PtuDevice::execute(const Token& t, std::int64_t now_ns) {
    ++counters_.commands;
    const bool echo_before = modes(t.link).echo;
    std::int64_t emit_at = now_ns;
    const std::string response = respond(t, now_ns, emit_at);
    if (late_left_ > 0) {
        --late_left_;
        ++counters_.replies_late;
        emit_at += late_delay_ns_;
    }
    busy_until_ns_ = std::max(busy_until_ns_, emit_at);
    if (lost_rate_ > 0.0 && uniform01() < lost_rate_) {
        ++counters_.replies_lost;
        return;
    }
    if (echo_before) send(t.text + t.delimiter, now_ns, t.link);
    send((t.delimiter == '\r' ? "\n" : "") + response, emit_at, t.link);
}

// ---- the command table ----------------------------------------------------------------------

/// The unit's command set as a table: one handler per family of commands (the pan and tilt forms,
/// the query and the set form), found by the parsed command. A friend of PtuDevice.
struct PtuCommands {
    /// One parsed command, as its handler sees it.
    struct Call {
        PtuDevice& d;
        Command command;
        Axis ax;                   ///< the command's axis (pan for axis-less commands)
        PtuDevice::AxisState& a;   ///< that axis
        bool query;                ///< no argument given
        std::int64_t arg;          ///< the argument (0 in a query)
        ptu::Feedback fb;          ///< the link's feedback mode when the command arrived
        PtuDevice::LinkModes& link;
        std::int64_t now_ns;
        std::int64_t& emit_at;     ///< when the reply goes out (later for A and resets)
    };
    using Handler = std::string (*)(Call&);

    /// The handler of `c`; null for a command the unit does not know.
    static Handler handler(Command c);

    static std::string result(const std::string& error) {
        return error.empty() ? fmt::ok_line() : fmt::error_line(error);
    }

    static std::string position(Call& c) {
        if (c.query) return fmt::value_line(fmt::position(c.ax, c.d.reported_position(c.ax, c.now_ns), c.fb));
        return result(c.d.set_position(c.ax, c.arg, c.now_ns));
    }
    static std::string offset(Call& c) {
        if (c.query) {
            const double tgt = c.a.slaved_target.value_or(c.a.target);
            return fmt::value_line(
                fmt::target_position(c.ax, c.ax == Axis::pan ? c.d.wrap(tgt) : std::llround(tgt), c.fb));
        }
        const double from = c.d.config_.po_from_target ? c.a.target : c.d.sample(c.ax, c.now_ns).counts;
        return result(c.d.move_to(c.ax, std::round(from) + static_cast<double>(c.arg), c.now_ns));
    }
    static std::string resolution(Call& c) {
        return fmt::value_line(fmt::resolution(c.d.resolution_arcsec(c.ax), c.fb));
    }
    static std::string speed(Call& c) {
        if (c.query)
            return fmt::value_line(fmt::desired_speed(
                c.ax, c.d.control_ == ptu::ControlMode::velocity ? c.a.velocity_cmd : c.a.cfg.speed, c.fb));
        return result(c.d.set_speed(c.ax, c.arg, c.now_ns));
    }
    static std::string speed_delta(Call& c) {
        const bool velocity = c.d.control_ == ptu::ControlMode::velocity;
        const double v = c.d.sample(c.ax, c.now_ns).velocity_pos_per_s;
        const std::int64_t current = std::llround(velocity ? v : std::abs(v));
        if (c.query) return fmt::value_line(fmt::current_speed(c.ax, current, c.fb));
        const std::int64_t desired = velocity ? c.a.velocity_cmd : c.a.cfg.speed;
        return result(
            c.d.set_speed(c.ax, (c.d.config_.pd_adds_to == PtuSpeedDelta::current ? current : desired) + c.arg, c.now_ns));
    }
    static std::string acceleration(Call& c) {
        if (c.query)
            return fmt::value_line(fmt::acceleration(c.ax, c.a.cfg.acceleration, c.fb, c.d.config_.acceleration_units));
        if (c.arg < 1) return fmt::error_line(fmt::illegal_argument());
        c.a.cfg.acceleration = c.arg;  // used from the next move on (not on the fly)
        return fmt::ok_line();
    }
    static std::string base_speed(Call& c) {
        if (c.query) return fmt::value_line(fmt::base_speed(c.ax, c.a.cfg.base_speed, c.fb));
        if (c.arg > c.a.cfg.upper_speed) return fmt::error_line(fmt::max_speed_error(c.ax, c.a.cfg.upper_speed));
        if (c.arg < 0) return fmt::error_line(fmt::min_speed_error(0));
        c.a.cfg.base_speed = c.arg;
        return fmt::ok_line();
    }
    static std::string upper_speed(Call& c) {
        if (c.query) return fmt::value_line(fmt::upper_speed(c.ax, c.a.cfg.upper_speed, c.fb));
        const PtuAxisConfig& factory = c.ax == Axis::pan ? c.d.config_.pan : c.d.config_.tilt;
        const auto hw_max = static_cast<std::int64_t>(std::llround(static_cast<double>(factory.upper_speed) *
                                                                   step_factor(factory.step_mode) /
                                                                   step_factor(c.a.cfg.step_mode)));
        if (c.arg > hw_max) return fmt::error_line(fmt::max_speed_error(c.ax, hw_max));
        if (c.arg < c.a.cfg.lower_speed) return fmt::error_line(fmt::min_speed_error(c.a.cfg.lower_speed));
        c.a.cfg.upper_speed = c.arg;
        return fmt::ok_line();
    }
    static std::string lower_speed(Call& c) {
        if (c.query) return fmt::value_line(fmt::lower_speed(c.ax, c.a.cfg.lower_speed, c.fb));
        if (c.arg < 0) return fmt::error_line(fmt::min_speed_error(0));
        if (c.arg > c.a.cfg.upper_speed) return fmt::error_line(fmt::max_speed_error(c.ax, c.a.cfg.upper_speed));
        c.a.cfg.lower_speed = c.arg;
        return fmt::ok_line();
    }
    static std::string min_position(Call& c) {
        return fmt::value_line(fmt::min_position(c.ax, c.d.min_bound(c.ax), c.fb));
    }
    static std::string max_position(Call& c) {
        return fmt::value_line(fmt::max_position(c.ax, c.d.max_bound(c.ax), c.fb));
    }
    static std::string user_min(Call& c) {
        if (c.query) return fmt::value_line(fmt::min_position(c.ax, c.a.cfg.user_min_counts, c.fb));
        c.a.cfg.user_min_counts = c.arg;
        return fmt::ok_line();
    }
    static std::string user_max(Call& c) {
        if (c.query) return fmt::value_line(fmt::max_position(c.ax, c.a.cfg.user_max_counts, c.fb));
        c.a.cfg.user_max_counts = c.arg;
        return fmt::ok_line();
    }
    static std::string await(Call& c) {
        if (c.d.slaved_) {
            for (const Axis x : {Axis::pan, Axis::tilt}) {
                PtuDevice::AxisState& s = c.d.axis(x);
                if (!s.slaved_target) continue;
                s.target = *s.slaved_target;
                s.slaved_target.reset();
                s.velocity_cmd = 0;
                c.d.replan(x, c.now_ns);
            }
        }
        c.emit_at = c.d.motion_end_ns(c.now_ns);
        return fmt::ok_line();
    }
    static std::string halt(Call& c) {
        if (c.command != Command::ht) c.d.halt(Axis::pan, c.now_ns);
        if (c.command != Command::hp) c.d.halt(Axis::tilt, c.now_ns);
        return fmt::ok_line();
    }
    static std::string immediate(Call& c) {
        c.d.slaved_ = false;
        for (const Axis x : {Axis::pan, Axis::tilt}) {
            PtuDevice::AxisState& s = c.d.axis(x);
            if (!s.slaved_target) continue;
            s.target = *s.slaved_target;
            s.slaved_target.reset();
            c.d.replan(x, c.now_ns);
        }
        return fmt::ok_line();
    }
    static std::string slaved(Call& c) {
        c.d.slaved_ = true;
        return fmt::ok_line();
    }
    static std::string reset(Call& c) {
        const ptu::ResetTarget target = c.command == Command::rs   ? ptu::ResetTarget::both_at_once
                                        : c.command == Command::rp ? ptu::ResetTarget::pan
                                        : c.command == Command::rt ? ptu::ResetTarget::tilt
                                                                   : ptu::ResetTarget::both;
        c.emit_at = c.d.reset(target, c.now_ns);
        return fmt::reset_line(target);
    }
    static std::string limits(Call& c) {
        if (c.command == Command::l) return fmt::value_line(fmt::limit_mode(c.d.limits_));
        c.d.limits_ = c.command == Command::le   ? ptu::LimitMode::factory
                      : c.command == Command::ld ? ptu::LimitMode::disabled
                                                 : ptu::LimitMode::user;
        for (const Axis x : {Axis::pan, Axis::tilt}) c.d.set_motion(x, c.d.axis(x).history.back());
        return fmt::ok_line();
    }
    static std::string control(Call& c) {
        if (c.command == Command::c) return fmt::value_line(fmt::control_mode(c.d.control_));
        const auto mode = c.command == Command::ci ? ptu::ControlMode::independent : ptu::ControlMode::velocity;
        if (mode != c.d.control_) {
            c.d.control_ = mode;
            c.d.halt(Axis::pan, c.now_ns);
            c.d.halt(Axis::tilt, c.now_ns);
        }
        return fmt::ok_line();
    }
    static std::string continuous(Call& c) {
        if (c.command == Command::pc) return fmt::value_line(fmt::continuous_pan(c.d.continuous_));
        c.d.continuous_ = c.command == Command::pce;
        c.d.set_motion(Axis::pan, c.d.pan_.history.back());
        return fmt::ok_line();
    }
    static std::string echo(Call& c) {
        if (c.command == Command::e) return fmt::value_line(fmt::echo(c.link.echo));
        c.link.echo = c.command == Command::ee;
        return fmt::ok_line();
    }
    static std::string feedback(Call& c) {
        if (c.command == Command::f) return fmt::value_line(fmt::feedback(c.link.feedback));
        c.link.feedback = c.command == Command::ft ? ptu::Feedback::terse : ptu::Feedback::verbose;
        return fmt::ok_line();
    }
    static std::string version(Call& c) { return fmt::value_line(c.d.config_.version); }
    static std::string unit_status(Call& c) { return fmt::value_line(c.d.config_.unit_status); }
    static std::string step_mode(Call& c) {
        if (c.command == Command::wp || c.command == Command::wt)
            return fmt::value_line(fmt::step_mode(c.ax, c.a.cfg.step_mode));
        c.d.set_step_mode(c.ax, step_mode_of(c.command), c.now_ns);
        return fmt::ok_line();
    }
    static ptu::StepMode step_mode_of(Command c) {
        switch (c) {
            case Command::wpf: case Command::wtf: return ptu::StepMode::full;
            case Command::wph: case Command::wth: return ptu::StepMode::half;
            case Command::wpq: case Command::wtq: return ptu::StepMode::quarter;
            case Command::wpe: case Command::wte: return ptu::StepMode::eighth;
            default: return ptu::StepMode::automatic;
        }
    }
};

PtuCommands::Handler PtuCommands::handler(Command command) {
    struct Row {
        Command command;
        Handler handler;
    };
    static constexpr Row kRows[] = {
        {Command::pp, position},      {Command::tp, position},      {Command::po, offset},
        {Command::to, offset},        {Command::pr, resolution},    {Command::tr, resolution},
        {Command::ps, speed},         {Command::ts, speed},         {Command::pd, speed_delta},
        {Command::td, speed_delta},   {Command::pa, acceleration},  {Command::ta, acceleration},
        {Command::pb, base_speed},    {Command::tb, base_speed},    {Command::pu, upper_speed},
        {Command::tu, upper_speed},   {Command::pl, lower_speed},   {Command::tl, lower_speed},
        {Command::pn, min_position},  {Command::tn, min_position},  {Command::px, max_position},
        {Command::tx, max_position},  {Command::pnu, user_min},     {Command::tnu, user_min},
        {Command::pxu, user_max},     {Command::txu, user_max},     {Command::a, await},
        {Command::h, halt},           {Command::hp, halt},          {Command::ht, halt},
        {Command::i, immediate},      {Command::s, slaved},         {Command::r, reset},
        {Command::rs, reset},         {Command::rp, reset},         {Command::rt, reset},
        {Command::l, limits},         {Command::le, limits},        {Command::ld, limits},
        {Command::lu, limits},        {Command::c, control},        {Command::ci, control},
        {Command::cv, control},       {Command::pc, continuous},    {Command::pce, continuous},
        {Command::pcd, continuous},   {Command::e, echo},           {Command::ee, echo},
        {Command::ed, echo},          {Command::f, feedback},       {Command::ft, feedback},
        {Command::fv, feedback},      {Command::v, version},        {Command::o, unit_status},
        {Command::wp, step_mode},     {Command::wt, step_mode},     {Command::wpf, step_mode},
        {Command::wph, step_mode},    {Command::wpq, step_mode},    {Command::wpe, step_mode},
        {Command::wpa, step_mode},    {Command::wtf, step_mode},    {Command::wth, step_mode},
        {Command::wtq, step_mode},    {Command::wte, step_mode},    {Command::wta, step_mode},
    };
    for (const Row& r : kRows)
        if (r.command == command) return r.handler;
    return nullptr;
}

std::string PtuDevice::respond(const Token& t, std::int64_t now_ns, std::int64_t& emit_at) {
    const ptu::Request req = ptu::parse_request(t.text);
    LinkModes& link_modes = modes(t.link);
    const ptu::Feedback fb = link_modes.feedback;
    if (req.command == Command::unknown) {
        const std::string u = upper(t.text);
        if (!u.empty() && u.front() == 'B' && u.find_first_not_of("0123456789+-,", 1) == std::string::npos)
            return respond_b(u, now_ns, fb);
        return respond_extra(u, now_ns);
    }
    const PtuCommands::Handler handler = PtuCommands::handler(req.command);
    if (handler == nullptr) return fmt::error_line(fmt::illegal_command());
    const Axis ax = ptu::axis_of(req.command).value_or(Axis::pan);
    PtuCommands::Call call{*this, req.command, ax, axis(ax), !req.argument, req.argument.value_or(0), fb,
                           link_modes, now_ns, emit_at};
    return handler(call);
}

std::string PtuDevice::respond_extra(std::string_view u, std::int64_t now_ns) {
    (void)now_ns;
    const auto is = [&](std::string_view s) { return u == s; };
    if (is("CEC") || is("CED") || is("RD") || is("RE") || is("RQ") || is("DS") || is("DR") || is("DF"))
        return fmt::ok_line();
    if (u.size() >= 2 && u.front() == '@' && u[1] == '(') return fmt::ok_line();
    if (is("NI")) return fmt::value_line(config_.network_info);
    if (is("VV")) return fmt::value_line("v3.5.2");
    if (is("VM")) return fmt::value_line("PTU-D48E");
    if (is("VS")) return fmt::value_line("00000001");
    if (u.size() >= 2 && (u[0] == 'P' || u[0] == 'T') && (u[1] == 'H' || u[1] == 'M')) {
        AxisState& a = axis(u[0] == 'P' ? Axis::pan : Axis::tilt);
        const bool hold = u[1] == 'H';
        const std::string word = u[0] == 'P' ? "Pan" : "Tilt";
        if (u.size() == 2) {
            const char m = hold ? a.hold_power : a.move_power;
            const char* name = m == 'L' ? "LOW" : m == 'H' ? "HIGH" : m == 'O' ? "OFF" : "REGULAR";
            return fmt::value_line(word + " in " + name + (hold ? " hold" : " move") + " power mode");
        }
        if (u.size() == 3) {
            const char m = u[2];
            if (hold && (m == 'L' || m == 'R' || m == 'O')) {
                a.hold_power = m;
                return fmt::ok_line();
            }
            if (!hold && (m == 'L' || m == 'R' || m == 'H')) {
                a.move_power = m;
                return fmt::ok_line();
            }
        }
        return fmt::error_line(fmt::illegal_command());
    }
    if (u.size() >= 3 && (u.substr(0, 3) == "RPS" || u.substr(0, 3) == "RTS")) {
        AxisState& a = axis(u[1] == 'P' ? Axis::pan : Axis::tilt);
        const std::string_view digits = u.substr(3);
        if (digits.empty()) return fmt::value_line(std::to_string(a.cfg.reset_speed));
        std::int64_t v = 0;
        for (const char c : digits) {
            if (c < '0' || c > '9' || v > 1'000'000) return fmt::error_line(fmt::illegal_argument());
            v = v * 10 + (c - '0');
        }
        if (v > a.cfg.upper_speed) return fmt::error_line(fmt::max_speed_error(u[1] == 'P' ? Axis::pan : Axis::tilt, a.cfg.upper_speed));
        a.cfg.reset_speed = v;
        return fmt::ok_line();
    }
    return fmt::error_line(fmt::illegal_command());
}

}  // namespace r2d::sim
