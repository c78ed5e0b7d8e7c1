#include "r2d/sim/device.hpp"

#include "sim_time.hpp"

#include "r2d/scip/encoding.hpp"
#include "r2d/scip/reply_encoder.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <stdexcept>
#include <tuple>

namespace r2d::sim {

using ScipCommand = scip::Command;
using scip::Status;

namespace {

constexpr std::int64_t kNsPerMs = 1'000'000;
constexpr std::uint32_t kValidBitRates[] = {19200, 38400, 57600, 115200, 250000, 500000, 750000};

Status code(char hi, char lo) { return Status::of(hi, lo); }
Status numeric_status(int n) {
    return Status::of(static_cast<char>('0' + (n / 10) % 10), static_cast<char>('0' + n % 10));
}

std::optional<int> digits(std::string_view s) {
    if (s.empty()) return std::nullopt;
    int v = 0;
    for (const char c : s) {
        if (c < '0' || c > '9') return std::nullopt;
        v = v * 10 + (c - '0');
    }
    return v;
}

/// Status of a fixed-width command whose body has the wrong length: too short (0C) or too
/// long (0D), the SCIP 2.2 reading of these codes.
Status length_status(std::size_t got, std::size_t want) {
    return got < want ? code('0', 'C') : code('0', 'D');
}

std::int64_t ms_to_ns(double ms) { return std::llround(ms * 1e6); }

/// Moves a checksum character to another one of the checksum range 0x30..0x6F, so that the
/// line fails its check and nothing else changes.
void shift_checksum(std::string& bytes, std::size_t pos, Noise& noise) {
    const int old = bytes[pos] - 0x30;
    const int shift = 1 + static_cast<int>(noise.bits() % 63);
    bytes[pos] = static_cast<char>(0x30 + (old + shift) % 64);
}

}  // namespace

std::string command_name(ScipCommand c) {
    const std::string_view s = scip::symbol(c);
    return s.empty() ? std::string("unknown") : std::string(s);
}

Utm30lxDevice::Utm30lxDevice(DeviceConfig config, Scene scene, std::shared_ptr<PoseSource> poses,
                             std::int64_t power_up_ns)
    : config_(std::move(config)),
      geometry_([&] {
          auto g = calib::ScanGeometry::from_pp(config_.identity.pp);
          if (!g) throw std::invalid_argument("UTM-30LX identity: " + g.error().message);
          return *g;
      }()),
      scene_(std::move(scene)),
      poses_(std::move(poses)),
      noise_(config_.seed) {
    config_.range.dmin_mm = static_cast<std::uint32_t>(config_.identity.pp.dmin_mm);
    config_.range.dmax_mm = static_cast<std::uint32_t>(config_.identity.pp.dmax_mm);
    if (config_.timing.scan_period_ms > 0)
        geometry_ = geometry_.with_scan_period_s(true_scan_period_ms(config_.timing) / 1000.0);
    scan_period_ns_ = geometry_.scan_period_s() * 1e9;
    sweep_ns_ = geometry_.step_time_offset_ns(geometry_.last_step());
    corrupt_rate_ = config_.faults.corrupt_rate;
    drop_rate_ = config_.faults.drop_rate;
    trouble_ = config_.faults.trouble;
    corrupt_status_rate_ = config_.faults.corrupt_status_rate;
    corrupt_timestamp_rate_ = config_.faults.corrupt_timestamp_rate;
    corrupt_info_rate_ = config_.faults.corrupt_info_rate;
    truncate_rate_ = config_.faults.truncate_rate;
    missing_empty_line_rate_ = config_.faults.missing_empty_line_rate;
    intensity_quirk_ = config_.faults.intensity_quirk.enabled;
    schedule_ = config_.faults.schedule;
    std::stable_sort(schedule_.begin(), schedule_.end(),
                     [](const ScheduledFault& a, const ScheduledFault& b) { return a.at_ms < b.at_ms; });
    schedule_origin_ns_ = power_up_ns;
    if (!poses_) poses_ = std::make_shared<StaticPose>(Pose{});
    power_up(power_up_ns);
}

void Utm30lxDevice::power_up(std::int64_t t_ns) {
    laser_on_ = false;
    tm_mode_ = false;
    bit_rate_ = config_.protocol.initial_bit_rate;
    stream_ = Stream{};
    pending_.clear();
    input_.clear();
    discarding_line_ = false;
    ready_ns_ = t_ns + ms_to_ns(config_.timing.boot_delay_ms);
    scan_origin_ns_ = ready_ns_;
    last_reply_emit_ns_ = t_ns;
    last_received_ns_ = t_ns;
    reset_timer(t_ns, config_.timing.timer_start_ms);
    crystal_origin_ns_ = t_ns;  // the oscillator starts again with the power
    if (config_.timing.scan_clock == ScanClock::timer) {
        first_scan_timer_ms_ = first_phase_locked_scan_ms();
        scan_origin_ns_ = scan_start_ns(0);
    }
}

void Utm30lxDevice::reset_timer(std::int64_t t_ns, std::uint32_t value_ms) {
    timer_base_ns_ = t_ns;
    timer_base_ms_ = value_ms % scip::kTimestampModulus;
}

std::uint32_t Utm30lxDevice::timer_ms(std::int64_t t_ns) const {
    if (t_ns >= freeze_from_ns_ && t_ns < freeze_until_ns_) return frozen_ms_;
    const double elapsed_ms = timer_elapsed_ms(timer_base_ns_, t_ns);
    const auto ticks = static_cast<std::int64_t>(std::floor(elapsed_ms));
    constexpr auto kMod = static_cast<std::int64_t>(scip::kTimestampModulus);
    std::int64_t v = (static_cast<std::int64_t>(timer_base_ms_) + ticks) % kMod;
    if (v < 0) v += kMod;
    return static_cast<std::uint32_t>(v);
}

double Utm30lxDevice::timer_elapsed_ms(std::int64_t from_ns, std::int64_t t_ns) const noexcept {
    return static_cast<double>(t_ns - from_ns) * config_.timing.clock_gain / 1e6;
}

std::int64_t Utm30lxDevice::crystal_instant_ns(double elapsed_ms) const {
    const double guess_ns = std::ceil(elapsed_ms * 1e6 / config_.timing.clock_gain);
    auto t = crystal_origin_ns_ + static_cast<std::int64_t>(guess_ns);
    // Settled on the timer's own arithmetic, so that a phase of 0 never reads the millisecond
    // before (the guess's rounding can miss by a nanosecond).
    while (timer_elapsed_ms(crystal_origin_ns_, t) < elapsed_ms) ++t;
    while (timer_elapsed_ms(crystal_origin_ns_, t - 1) >= elapsed_ms) --t;
    return t;
}

double Utm30lxDevice::first_phase_locked_scan_ms() const {
    const double phase_ms = config_.timing.scan_timer_phase_ms;
    const double ready_ms = timer_elapsed_ms(crystal_origin_ns_, ready_ns_);
    double first_ms = std::max(0.0, std::ceil(ready_ms - phase_ms)) + phase_ms;
    if (crystal_instant_ns(first_ms) < ready_ns_) first_ms += 1.0;
    return first_ms;
}

std::int64_t Utm30lxDevice::scan_start_ns(std::int64_t k) const {
    if (config_.timing.scan_clock == ScanClock::timer)
        return crystal_instant_ns(first_scan_timer_ms_ + static_cast<double>(k) * config_.timing.scan_period_ms);
    return scan_origin_ns_ + std::llround(static_cast<double>(k) * scan_period_ns_);
}

std::int64_t Utm30lxDevice::first_scan_after(std::int64_t t_ns) const {
    if (t_ns < scan_origin_ns_) return 0;
    auto k = static_cast<std::int64_t>(std::floor(static_cast<double>(t_ns - scan_origin_ns_) / scan_period_ns_));
    while (scan_start_ns(k) <= t_ns) ++k;
    while (k > 0 && scan_start_ns(k - 1) > t_ns) --k;
    return k;
}

// ---------------------------------------------------------------------------------------------
// Event processing

std::int64_t Utm30lxDevice::next_schedule_ns() const {
    if (schedule_next_ >= schedule_.size()) return kNeverNs;
    return schedule_origin_ns_ + schedule_[schedule_next_].at_ms * kNsPerMs;
}

std::int64_t Utm30lxDevice::next_internal_event_ns() const {
    std::int64_t t = next_schedule_ns();
    if (unplugged_) return std::min(t, replug_ns_);
    if (stream_.active) t = std::min(t, scan_start_ns(stream_.next_k));
    for (const PendingScan& p : pending_) t = std::min(t, p.emit_ns);
    return t;
}

void Utm30lxDevice::advance(std::int64_t now_ns) {
    for (;;) {
        const std::int64_t t = next_internal_event_ns();
        if (t > now_ns) return;
        // A scheduled fault acts before anything else due at the same instant.
        if (t == next_schedule_ns()) {
            const ScheduledFault f = schedule_[schedule_next_++];
            apply_scheduled(f, t);
            continue;
        }
        if (unplugged_) {
            unplugged_ = false;
            power_up(replug_ns_);
            push({ChunkKind::replug, replug_ns_, {}, std::nullopt});
            continue;
        }
        // Earliest pending emission first; on a tie, emit before starting the next scan.
        auto it = std::min_element(pending_.begin(), pending_.end(),
                                   [](const PendingScan& a, const PendingScan& b) { return a.emit_ns < b.emit_ns; });
        if (it != pending_.end() && it->emit_ns == t) {
            const PendingScan p = *it;
            pending_.erase(it);
            emit_scan(p);
            continue;
        }
        start_stream_scan(t);
    }
}

void Utm30lxDevice::start_stream_scan(std::int64_t t_ns) {
    Stream& s = stream_;
    PendingScan p;
    p.command = s.command;
    const int remaining = s.count == 0 ? 0 : s.count - s.consumed - 1;
    p.echo = scip::data_block_echo(s.echo, static_cast<unsigned>(remaining));
    p.start = s.start;
    p.end = s.end;
    p.cluster = s.cluster;
    p.step0_ns = t_ns;
    p.emit_ns = t_ns + sweep_ns_;
    ++s.consumed;
    s.next_k += 1 + s.interval;
    if (s.count != 0 && s.consumed >= s.count) {
        s.active = false;
        p.last_of_stream = true;
    }
    pending_.push_back(std::move(p));
}

int Utm30lxDevice::hw_status_for_block(std::int64_t t_ns) {
    if (hw_code_ != 0 && t_ns >= hw_until_ns_) {
        hw_code_ = hw_then_code_;
        hw_then_code_ = 0;
        hw_until_ns_ = kNeverNs;
        if (hw_code_ == 0) hw_recovery_pending_ = true;
    }
    if (hw_code_ != 0) return hw_code_;
    if (hw_recovery_pending_) {
        hw_recovery_pending_ = false;
        return 98;
    }
    return 0;
}

void Utm30lxDevice::emit_scan(const PendingScan& p) {
    if (p.last_of_stream) laser_on_ = false;
    if (stalled_at(p.emit_ns)) {
        ++counters_.scans_stalled;
        return;
    }
    const int hw = hw_status_for_block(p.emit_ns);
    if (hw != 0) {
        std::string bytes = p.echo;
        bytes += '\n';
        scip::append_status_line(bytes, numeric_status(hw));
        bytes += '\n';
        corrupt_lines(bytes, Shape::plain);
        ++counters_.hw_fault_blocks;
        push({ChunkKind::scan, p.emit_ns, std::move(bytes), std::nullopt});
        return;
    }
    ScanRecord rec = scan_record(p, cast_beams(p));
    std::string bytes = p.echo;
    bytes += '\n';
    scip::append_status_line(bytes, p.single ? code('0', '0') : code('9', '9'));
    scip::append_timestamp_line(bytes, rec.timestamp_ms);
    const std::size_t data_begin = bytes.size();
    scip::append_data_lines(bytes, rec.ranges_mm, rec.intensities, scip::distance_width(p.command));
    const std::size_t data_end = bytes.size();
    bytes += '\n';
    damage_scan(bytes, data_begin, data_end, rec);
    ++counters_.scans_sent;
    push({ChunkKind::scan, p.emit_ns, std::move(bytes), std::move(rec)});
}

std::vector<Measurement> Utm30lxDevice::cast_beams(const PendingScan& p) {
    std::vector<Measurement> beams;
    beams.reserve(static_cast<std::size_t>(p.end - p.start + 1));
    for (int i = p.start; i <= p.end; ++i) {
        const std::int64_t t = p.step0_ns + geometry_.step_time_offset_ns(i);
        const Pose pose = poses_->pose_at(t);
        const Eigen::Vector3d dir = pose.orientation * calib::beam_direction(geometry_, i);
        beams.push_back(measure(scene_.cast(pose.position_m, dir), config_.range, noise_));
    }
    return beams;
}

ScanRecord Utm30lxDevice::scan_record(const PendingScan& p, const std::vector<Measurement>& beams) {
    ScanRecord rec;
    rec.seq = scan_seq_++;
    rec.command = p.command;
    rec.start_step = p.start;
    rec.end_step = p.end;
    rec.cluster = p.cluster;
    rec.step0_ns = p.step0_ns;
    const int steps = p.end - p.start + 1;
    const bool with_intensity = scip::has_intensity(p.command);
    const int c = std::max(1, p.cluster);
    const int groups = config_.protocol.cluster_floor ? steps / c : (steps + c - 1) / c;
    const auto valid = [&](std::uint32_t v) { return v >= config_.range.dmin_mm && v <= config_.range.dmax_mm; };
    for (int g = 0; g < groups; ++g) {
        const int first = g * c;
        const int last = std::min(steps, first + c) - 1;
        // The cluster reports its minimum valid value; with none valid, the smallest error code.
        int best = -1;
        for (int j = first; j <= last; ++j) {
            const std::uint32_t v = beams[static_cast<std::size_t>(j)].range_mm;
            if (!valid(v)) continue;
            if (best < 0 || v < beams[static_cast<std::size_t>(best)].range_mm) best = j;
        }
        if (best < 0) {
            best = first;
            for (int j = first; j <= last; ++j)
                if (beams[static_cast<std::size_t>(j)].range_mm < beams[static_cast<std::size_t>(best)].range_mm) best = j;
        }
        const Measurement& m = beams[static_cast<std::size_t>(best)];
        rec.ranges_mm.push_back(m.range_mm);
        if (with_intensity) rec.intensities.push_back(m.intensity);
        rec.truth_range_m.push_back(m.truth_range_m);
    }
    std::int64_t stamp_at = p.step0_ns + std::llround(config_.timing.stamp_latency_ms * 1e6);
    if (config_.timing.timestamp_reference == TimestampReference::rear)
        stamp_at += std::llround(geometry_.rear_time_offset_s() * 1e9);
    rec.timestamp_ms = timer_ms(stamp_at);
    return rec;
}

void Utm30lxDevice::damage_scan(std::string& bytes, std::size_t data_begin, std::size_t data_end, ScanRecord& rec) {
    if (corrupt_rate_ > 0 && data_end > data_begin && noise_.uniform01() < corrupt_rate_) {
        // Alter the checksum of one data line (its last character before LF) to another
        // character of the checksum range, so exactly this line fails.
        std::vector<std::size_t> checksum_pos;
        for (std::size_t i = data_begin; i < data_end; ++i)
            if (bytes[i] == '\n') checksum_pos.push_back(i - 1);
        const std::size_t pos = checksum_pos[noise_.bits() % checksum_pos.size()];
        shift_checksum(bytes, pos, noise_);
        rec.corrupted = true;
        ++counters_.scans_corrupted;
    }
    std::tie(rec.status_corrupted, rec.timestamp_corrupted) = corrupt_lines(bytes, Shape::timestamped);
    if (truncate_rate_ > 0 && data_end > data_begin && noise_.uniform01() < truncate_rate_) {
        // Cut inside one data line: at least one of its characters is sent, its checksum and
        // LF are not, nor anything after it.
        std::vector<std::size_t> line_begin, line_end;
        for (std::size_t i = data_begin, b = data_begin; i < data_end; ++i) {
            if (bytes[i] != '\n') continue;
            line_begin.push_back(b);
            line_end.push_back(i);
            b = i + 1;
        }
        const std::size_t idx = noise_.bits() % line_begin.size();
        const std::size_t length = line_end[idx] - line_begin[idx];  // >= 2: data and checksum
        const std::size_t cut = line_begin[idx] + 1 + noise_.bits() % (length - 1);
        counters_.bytes_truncated += bytes.size() - cut;
        ++counters_.scans_truncated;
        bytes.resize(cut);
        rec.truncated = true;
    } else if (missing_empty_line_rate_ > 0 && noise_.uniform01() < missing_empty_line_rate_) {
        bytes.pop_back();  // "\n\n" becomes "\n"
        ++counters_.scans_missing_empty_line;
        rec.missing_empty_line = true;
    }
    if (drop_rate_ > 0) drop_bytes(bytes, rec);
}

void Utm30lxDevice::drop_bytes(std::string& bytes, ScanRecord& rec) {
    std::string kept;
    kept.reserve(bytes.size());
    std::uint64_t dropped = 0;
    for (const char ch : bytes) {
        if (noise_.uniform01() < drop_rate_) ++dropped;
        else kept += ch;
    }
    if (dropped > 0) {
        counters_.bytes_dropped += dropped;
        ++counters_.scans_damaged_by_drop;
        rec.damaged_by_drop = true;
        bytes = std::move(kept);
    }
}

std::pair<bool, bool> Utm30lxDevice::corrupt_lines(std::string& bytes, Shape shape) {
    std::pair<bool, bool> hit{false, false};
    const std::size_t echo_end = bytes.find('\n');
    if (echo_end == std::string::npos) return hit;
    const std::size_t status_end = bytes.find('\n', echo_end + 1);
    if (status_end == std::string::npos || status_end == echo_end + 1) return hit;
    if (corrupt_status_rate_ > 0 && noise_.uniform01() < corrupt_status_rate_) {
        shift_checksum(bytes, status_end - 1, noise_);
        ++counters_.status_lines_corrupted;
        hit.first = true;
    }
    if (shape == Shape::timestamped && corrupt_timestamp_rate_ > 0) {
        const std::size_t stamp_end = bytes.find('\n', status_end + 1);
        if (stamp_end != std::string::npos && stamp_end > status_end + 1 &&
            noise_.uniform01() < corrupt_timestamp_rate_) {
            shift_checksum(bytes, stamp_end - 1, noise_);
            ++counters_.timestamp_lines_corrupted;
            hit.second = true;
        }
    }
    if (shape == Shape::info && corrupt_info_rate_ > 0 && noise_.uniform01() < corrupt_info_rate_) {
        std::vector<std::size_t> checksum_pos;
        for (std::size_t b = status_end + 1; b < bytes.size();) {
            const std::size_t e = bytes.find('\n', b);
            if (e == std::string::npos || e == b) break;  // the closing empty line
            checksum_pos.push_back(e - 1);
            b = e + 1;
        }
        if (!checksum_pos.empty()) {
            shift_checksum(bytes, checksum_pos[noise_.bits() % checksum_pos.size()], noise_);
            ++counters_.info_lines_corrupted;
        }
    }
    return hit;
}

void Utm30lxDevice::push(OutputChunk chunk) {
    const std::int64_t t = chunk.emit_ns;
    out_.emplace(t, std::move(chunk));
}

std::vector<OutputChunk> Utm30lxDevice::poll(std::int64_t now_ns) {
    advance(now_ns);
    std::vector<OutputChunk> due;
    while (!out_.empty() && out_.begin()->first <= now_ns) {
        due.push_back(std::move(out_.begin()->second));
        out_.erase(out_.begin());
    }
    return due;
}

std::optional<std::int64_t> Utm30lxDevice::next_event_ns() const {
    std::int64_t t = next_internal_event_ns();
    if (!out_.empty()) t = std::min(t, out_.begin()->first);
    if (t == kNeverNs) return std::nullopt;
    return t;
}

// ---------------------------------------------------------------------------------------------
// Input

void Utm30lxDevice::receive(std::string_view bytes, std::int64_t now_ns) {
    now_ns = std::max(now_ns, last_received_ns_);
    last_received_ns_ = now_ns;
    advance(now_ns);
    for (const char ch : bytes) {
        if (ch != '\n' && ch != '\r') {
            if (discarding_line_) continue;
            if (input_.size() >= kMaxRequestBytes) {
                input_.clear();
                discarding_line_ = true;
                ++counters_.input_lines_discarded;
                continue;
            }
            input_ += ch;
            continue;
        }
        // LF, CR and CR LF all end a line; the LF of CR LF ends an empty line, ignored like
        // the bare LF urg_library sends at open.
        discarding_line_ = false;
        if (input_.empty()) continue;
        const std::string line = std::move(input_);
        input_.clear();
        if (unplugged_ || now_ns < ready_ns_ || stalled_at(now_ns)) {
            ++counters_.requests_ignored;
            continue;
        }
        ++counters_.requests;
        handle_line(line, now_ns);
    }
}

std::int64_t Utm30lxDevice::next_reply_ns(std::int64_t now_ns, std::int64_t not_before_ns) {
    const Timing& timing = config_.timing;
    std::int64_t t = 0;
    if (timing.reply_timing == ReplyTiming::scan_grid) {
        // One reply per boundary: requests queued behind each other take successive ones.
        t = std::max({now_ns + ms_to_ns(timing.reply_delay_ms), last_reply_emit_ns_ + 1, not_before_ns});
        t = scan_start_ns(first_scan_after(t - 1));  // the first boundary at or after t
    } else {
        const double jitter = timing.reply_jitter_ms * (2.0 * noise_.uniform01() - 1.0);
        const double delay_ms = std::max(0.0, timing.reply_delay_ms + jitter);
        t = std::max({now_ns + ms_to_ns(delay_ms), last_reply_emit_ns_, not_before_ns});
    }
    last_reply_emit_ns_ = t;
    return t;
}

std::int64_t Utm30lxDevice::handled_ns(std::int64_t now_ns, std::int64_t emit_ns) const noexcept {
    return config_.timing.reply_timing == ReplyTiming::scan_grid ? emit_ns : now_ns;
}

void Utm30lxDevice::schedule_reply_at(std::string bytes, std::int64_t emit_ns, Shape shape) {
    corrupt_lines(bytes, shape);
    push({ChunkKind::reply, emit_ns, std::move(bytes), std::nullopt});
}

void Utm30lxDevice::reply(std::string_view line, Status status, std::int64_t now_ns, std::int64_t not_before_ns) {
    std::string out(line);
    out += '\n';
    scip::append_status_line(out, status);
    out += '\n';
    schedule_reply_at(std::move(out), next_reply_ns(now_ns, not_before_ns));
}

std::int64_t Utm30lxDevice::in_flight_emit_ns() const {
    std::int64_t t = 0;
    for (const PendingScan& p : pending_)
        if (!p.single) t = std::max(t, p.emit_ns + 1);
    return t;
}

void Utm30lxDevice::stop_stream(std::string_view line, std::int64_t now_ns) {
    // The block whose scan has started is finished and sent first (reference §4.3).
    const std::int64_t after = in_flight_emit_ns();
    for (PendingScan& p : pending_) p.last_of_stream = false;
    stream_.active = false;
    laser_on_ = false;
    reply(line, code('0', '0'), now_ns, after);
}

void Utm30lxDevice::handle_line(std::string_view line, std::int64_t now_ns) {
    const scip::ParsedRequest req = scip::parse_request(line);
    if (req.has_tag) {
        if (const auto err = scip::validate_tag(req.tag)) {
            reply(line, *err == scip::EncodeError::tag_too_long ? code('0', 'G') : code('0', 'H'), now_ns);
            return;
        }
    }
    const ScipCommand c = req.command;
    if (c == ScipCommand::unknown) {
        // "TMx" with an unknown control code is a TM request with a bad parameter.
        if (req.body.size() == 3 && req.body.substr(0, 2) == "TM")
            reply(line, code('0', '1'), now_ns);
        else
            reply(line, code('0', 'E'), now_ns);
        return;
    }
    if (c == ScipCommand::tm0 || c == ScipCommand::tm1 || c == ScipCommand::tm2) {
        handle_tm(req, line, now_ns);
        return;
    }
    if (tm_mode_) {
        reply(line, config_.protocol.tm_mode_status, now_ns);
        return;
    }
    const ProtocolOptions& opt = config_.protocol;
    const std::size_t want = scip::body_length(c);
    if (req.body.size() != want && !(c == ScipCommand::rt && !opt.rt_supported) &&
        !(c == ScipCommand::db && !opt.db_supported)) {
        reply(line, length_status(req.body.size(), want), now_ns);
        return;
    }
    switch (c) {
        case ScipCommand::vv:
        case ScipCommand::pp:
        case ScipCommand::ii:
        {
            const std::int64_t at = next_reply_ns(now_ns, 0);
            schedule_reply_at(info_reply(line, c, handled_ns(now_ns, at)), at, Shape::info);
            return;
        }
        case ScipCommand::bm:
            handle_bm(line, now_ns);
            return;
        case ScipCommand::qt:
            stop_stream(line, now_ns);
            return;
        case ScipCommand::rt:
            if (!opt.rt_supported) {
                reply(line, opt.unsupported_status, now_ns);
                return;
            }
            [[fallthrough]];
        case ScipCommand::rs:
            stop_stream(line, now_ns);
            reset_timer(now_ns, 0);
            bit_rate_ = opt.initial_bit_rate;
            return;
        case ScipCommand::scip20:
            reply(line, opt.scip20_status, now_ns);
            return;
        case ScipCommand::ss:
            handle_ss(req, line, now_ns);
            return;
        case ScipCommand::cr:
            reply(line, req.number ? code('0', '4') : code('0', '1'), now_ns);
            return;
        case ScipCommand::hs:
            if (req.body[2] != '0' && req.body[2] != '1') reply(line, code('0', '1'), now_ns);
            else reply(line, opt.hs_status, now_ns);
            return;
        case ScipCommand::db:
            handle_db(req, line, now_ns);
            return;
        default:
            handle_scan_command(req, line, now_ns);
            return;
    }
}

void Utm30lxDevice::handle_bm(std::string_view line, std::int64_t now_ns) {
    if (trouble_) reply(line, code('0', '1'), now_ns);
    else if (laser_on_) reply(line, code('0', '2'), now_ns);
    else {
        laser_on_ = true;
        reply(line, code('0', '0'), now_ns);
    }
}

void Utm30lxDevice::handle_ss(const scip::ParsedRequest& req, std::string_view line, std::int64_t now_ns) {
    if (!req.number) {
        reply(line, code('0', '1'), now_ns);
        return;
    }
    const std::uint32_t rate = *req.number;
    if (std::find(std::begin(kValidBitRates), std::end(kValidBitRates), rate) == std::end(kValidBitRates)) {
        reply(line, code('0', '2'), now_ns);
    } else if (rate == bit_rate_) {
        reply(line, config_.protocol.ss_already_set_status, now_ns);
    } else {
        bit_rate_ = rate;  // accepted, no effect on USB
        reply(line, code('0', '0'), now_ns);
    }
}

void Utm30lxDevice::handle_tm(const scip::ParsedRequest& req, std::string_view line, std::int64_t now_ns) {
    if (req.body.size() != 3) {
        reply(line, length_status(req.body.size(), 3), now_ns);
        return;
    }
    switch (req.command) {
        case ScipCommand::tm0:
            if (tm_mode_) {
                reply(line, code('0', '2'), now_ns);
                return;
            }
            tm_mode_ = true;
            stop_stream(line, now_ns);  // adjust mode: laser off, no stream
            return;
        case ScipCommand::tm2:
            if (!tm_mode_) {
                reply(line, code('0', '3'), now_ns);
                return;
            }
            tm_mode_ = false;
            reply(line, code('0', '0'), now_ns);
            return;
        default: {  // TM1
            if (!tm_mode_ && !config_.protocol.tm1_answers_outside_adjust) {
                reply(line, code('0', '4'), now_ns);
                return;
            }
            const std::int64_t at = next_reply_ns(now_ns, 0);
            std::string out(line);
            out += '\n';
            scip::append_status_line(out, code('0', '0'));
            scip::append_timestamp_line(out, timer_ms(handled_ns(now_ns, at)));
            out += '\n';
            schedule_reply_at(std::move(out), at, Shape::timestamped);
            return;
        }
    }
}

void Utm30lxDevice::handle_db(const scip::ParsedRequest& req, std::string_view line, std::int64_t now_ns) {
    if (!config_.protocol.db_supported) {
        reply(line, config_.protocol.unsupported_status, now_ns);
        return;
    }
    if (!req.number) {
        reply(line, code('0', '1'), now_ns);
        return;
    }
    constexpr int kMalfunction = 21;
    constexpr int kFailure = 50;
    constexpr std::int64_t kMalfunctionNs = 1000 * kNsPerMs;
    const bool failed = hw_code_ == kFailure && hw_until_ns_ == kNeverNs;
    switch (*req.number) {
        case 2:
        case 5:
            if (failed) {
                reply(line, code('0', '2'), now_ns);
                return;
            }
            hw_code_ = kFailure;
            hw_until_ns_ = kNeverNs;
            hw_then_code_ = 0;
            break;
        case 3:
        case 4:
            if (hw_code_ != 0) {
                reply(line, code('0', '2'), now_ns);
                return;
            }
            hw_code_ = kMalfunction;
            hw_until_ns_ = now_ns + kMalfunctionNs;
            hw_then_code_ = *req.number == 4 ? kFailure : 0;
            break;
        case 10:
            if (hw_code_ == 0) {
                reply(line, code('0', '3'), now_ns);
                return;
            }
            hw_code_ = 0;
            hw_then_code_ = 0;
            hw_recovery_pending_ = true;
            break;
        default:
            reply(line, code('0', '1'), now_ns);
            return;
    }
    reply(line, code('0', '0'), now_ns);
}

void Utm30lxDevice::handle_scan_command(const scip::ParsedRequest& req, std::string_view line, std::int64_t now_ns) {
    const ScipCommand c = req.command;
    const ProtocolOptions& opt = config_.protocol;
    if (((c == ScipCommand::ms || c == ScipCommand::gs) && !opt.two_char_supported) ||
        (c == ScipCommand::ge && !opt.ge_supported)) {
        reply(line, opt.unsupported_status, now_ns);
        return;
    }
    const std::string_view params = req.body.substr(2);
    const auto start = digits(params.substr(0, 4));
    if (!start) return reply(line, code('0', '1'), now_ns);
    const auto end = digits(params.substr(4, 4));
    if (!end) return reply(line, code('0', '2'), now_ns);
    const auto cluster = digits(params.substr(8, 2));
    if (!cluster) return reply(line, code('0', '3'), now_ns);
    const calib::PpValues& pp = config_.identity.pp;
    if (*end > pp.amax || *start < pp.amin) return reply(line, code('0', '4'), now_ns);
    if (*end < *start) return reply(line, code('0', '5'), now_ns);
    const bool continuous = scip::is_continuous(c);
    std::optional<int> interval = 0, count = 0;
    if (continuous) {
        interval = digits(params.substr(10, 1));
        if (!interval) return reply(line, code('0', '6'), now_ns);
        count = digits(params.substr(11, 2));
        if (!count) return reply(line, code('0', '7'), now_ns);
    }
    if (trouble_) return reply(line, code('5', '0'), now_ns);
    if (intensity_quirk_ && scip::has_intensity(c)) {
        // hokuyo_node's limit: span <= cluster x max_span_per_cluster_deg. Compared without
        // division, so the boundary (380 steps at cluster 1 and 95 deg) is exact.
        const IntensityQuirk& q = config_.faults.intensity_quirk;
        const double span_x_ares = static_cast<double>(*end - *start) * 360.0;
        const double limit_x_ares = std::max(1, *cluster) * q.max_span_per_cluster_deg * pp.ares;
        if (span_x_ares > limit_x_ares) {
            ++counters_.intensity_requests_refused;
            return reply(line, q.status, now_ns);
        }
    }

    if (continuous) {
        if (stream_.active && stream_.command == c) return reply(line, opt.repeated_command_status, now_ns);
        // A different continuous command replaces the running stream.
        laser_on_ = true;
        stream_ = Stream{};
        stream_.active = true;
        stream_.command = c;
        stream_.echo.assign(line);
        stream_.start = *start;
        stream_.end = *end;
        stream_.cluster = *cluster;
        stream_.interval = *interval;
        stream_.count = *count;
        reply(line, code('0', '0'), now_ns);
        // The stream starts with the first scan whose step 0 comes after the request; on the
        // scan grid, at or after the acknowledgement (the instant reply() reserved), which so
        // comes first.
        stream_.next_k = first_scan_after(handled_ns(now_ns, last_reply_emit_ns_ - 1));
        return;
    }
    if (!laser_on_) return reply(line, code('1', '0'), now_ns);
    for (const PendingScan& p : pending_)
        if (p.single && p.command == c) return reply(line, opt.repeated_command_status, now_ns);
    PendingScan p;
    p.command = c;
    p.echo.assign(line);
    p.start = *start;
    p.end = *end;
    p.cluster = *cluster;
    p.single = true;
    p.step0_ns = scan_start_ns(first_scan_after(now_ns));
    p.emit_ns = std::max(p.step0_ns + sweep_ns_, last_reply_emit_ns_);
    last_reply_emit_ns_ = p.emit_ns;
    pending_.push_back(std::move(p));
}

std::string Utm30lxDevice::info_reply(std::string_view line, ScipCommand c, std::int64_t now_ns) const {
    const Identity& id = config_.identity;
    std::string out(line);
    out += '\n';
    scip::append_status_line(out, code('0', '0'));
    if (c == ScipCommand::vv) {
        scip::append_info_line(out, "VEND", id.vendor);
        scip::append_info_line(out, "PROD", id.product);
        scip::append_info_line(out, "FIRM", id.firmware);
        scip::append_info_line(out, "PROT", id.protocol);
        scip::append_info_line(out, "SERI", id.serial);
    } else if (c == ScipCommand::pp) {
        const calib::PpValues& pp = id.pp;
        scip::append_info_line(out, "MODL", id.model);
        scip::append_info_line(out, "DMIN", std::to_string(pp.dmin_mm));
        scip::append_info_line(out, "DMAX", std::to_string(pp.dmax_mm));
        scip::append_info_line(out, "ARES", std::to_string(pp.ares));
        scip::append_info_line(out, "AMIN", std::to_string(pp.amin));
        scip::append_info_line(out, "AMAX", std::to_string(pp.amax));
        scip::append_info_line(out, "AFRT", std::to_string(pp.afrt));
        scip::append_info_line(out, "SCAN", std::to_string(pp.scan_rpm));
    } else {
        scip::append_info_line(out, "MODL", id.model);
        scip::append_info_line(out, "LASR", laser_on_ ? "ON" : "OFF");
        const std::size_t arrow = id.ii_scsp.find("<-");
        if (config_.protocol.scsp_checksum_truncated && arrow != std::string::npos) {
            // Some firmware sums only the text before "<-" (hokuyoaist's workaround): 'K'.
            const std::string text = "SCSP:" + id.ii_scsp;
            out += text;
            out += ';';
            out += scip::checksum(std::string_view(text).substr(0, 5 + arrow));
            out += '\n';
        } else {
            scip::append_info_line(out, "SCSP", id.ii_scsp);
        }
        scip::append_info_line(out, "MESM", id.ii_mesm);
        scip::append_info_line(out, "SBPS", id.ii_sbps);
        const std::uint32_t t = timer_ms(now_ns);
        if (config_.protocol.ii_time_scip4) {
            scip::append_info_line(out, "TIME", scip::encode(t, 4));
        } else {
            char hex[8];
            std::snprintf(hex, sizeof hex, "%06X", static_cast<unsigned>(t));
            scip::append_info_line(out, "TIME", hex);
        }
        scip::append_info_line(out, "STAT", trouble_ ? id.ii_trouble_stat : id.ii_stat);
    }
    out += '\n';
    return out;
}

// ---------------------------------------------------------------------------------------------
// Faults and host events

void Utm30lxDevice::disconnect(std::int64_t now_ns) {
    advance(now_ns);
    stream_ = Stream{};
    pending_.clear();
    out_.clear();
    laser_on_ = false;
    tm_mode_ = false;
    input_.clear();
    discarding_line_ = false;
    last_reply_emit_ns_ = now_ns;
}

void Utm30lxDevice::set_corrupt_rate(double f) { corrupt_rate_ = std::clamp(f, 0.0, 1.0); }
void Utm30lxDevice::set_drop_rate(double f) { drop_rate_ = std::clamp(f, 0.0, 1.0); }

void Utm30lxDevice::inject_garbage(std::size_t n, std::int64_t now_ns) {
    advance(now_ns);
    if (unplugged_) return;
    std::string bytes;
    bytes.reserve(n + 1);
    for (std::size_t i = 0; i < n; ++i) {
        char ch = static_cast<char>(noise_.bits() & 0xFF);
        if (ch == '\n') ch = 'X';  // never an LF inside the burst
        bytes += ch;
    }
    bytes += '\n';
    counters_.garbage_bytes += bytes.size();
    ++counters_.garbage_bursts;
    // Its own chunk, so it lands between two blocks and destroys none.
    push({ChunkKind::garbage, std::max(now_ns, stall_until_ns_), std::move(bytes), std::nullopt});
}

void Utm30lxDevice::stall(std::int64_t duration_ms, std::int64_t now_ns) {
    advance(now_ns);
    do_stall(duration_ms, now_ns);
}

void Utm30lxDevice::do_stall(std::int64_t duration_ms, std::int64_t now_ns) {
    stall_from_ns_ = now_ns;
    stall_until_ns_ = now_ns + std::max<std::int64_t>(0, duration_ms) * kNsPerMs;
    // Replies already queued are held until the stall ends, in order.
    std::multimap<std::int64_t, OutputChunk> held;
    for (auto& [t, chunk] : out_) {
        chunk.emit_ns = std::max(t, stall_until_ns_);
        const std::int64_t key = chunk.emit_ns;
        held.emplace(key, std::move(chunk));
    }
    out_ = std::move(held);
    last_reply_emit_ns_ = std::max(last_reply_emit_ns_, stall_until_ns_);
}

void Utm30lxDevice::unplug(std::int64_t duration_ms, std::int64_t now_ns) {
    advance(now_ns);
    do_unplug(duration_ms, now_ns);
}

void Utm30lxDevice::do_unplug(std::int64_t duration_ms, std::int64_t now_ns) {
    if (unplugged_) return;
    ++counters_.unplugs;
    stream_ = Stream{};
    pending_.clear();
    out_.clear();
    laser_on_ = false;
    unplugged_ = true;
    replug_ns_ = now_ns + std::max<std::int64_t>(0, duration_ms) * kNsPerMs;
    push({ChunkKind::unplug, now_ns, {}, std::nullopt});
}

void Utm30lxDevice::hw_fault(int fault_code, std::int64_t duration_ms, std::int64_t now_ns) {
    advance(now_ns);
    do_hw_fault(fault_code, duration_ms, now_ns);
}

void Utm30lxDevice::do_hw_fault(int fault_code, std::int64_t duration_ms, std::int64_t now_ns) {
    hw_code_ = std::clamp(fault_code, 21, 97);
    hw_until_ns_ = now_ns + std::max<std::int64_t>(0, duration_ms) * kNsPerMs;
    hw_then_code_ = 0;
}

void Utm30lxDevice::freeze_timestamp(std::int64_t duration_ms, std::int64_t now_ns) {
    advance(now_ns);
    do_freeze(duration_ms, now_ns);
}

void Utm30lxDevice::do_freeze(std::int64_t duration_ms, std::int64_t now_ns) {
    freeze_until_ns_ = 0;  // read the running timer, not a previous frozen value
    frozen_ms_ = timer_ms(now_ns);
    freeze_from_ns_ = now_ns;
    freeze_until_ns_ = now_ns + std::max<std::int64_t>(0, duration_ms) * kNsPerMs;
}

void Utm30lxDevice::set_trouble(bool on) { trouble_ = on; }

void Utm30lxDevice::set_line_corrupt_rate(LineKind kind, double f) {
    f = std::clamp(f, 0.0, 1.0);
    switch (kind) {
        case LineKind::data: corrupt_rate_ = f; return;
        case LineKind::status: corrupt_status_rate_ = f; return;
        case LineKind::timestamp: corrupt_timestamp_rate_ = f; return;
        case LineKind::info: corrupt_info_rate_ = f; return;
    }
}

double Utm30lxDevice::line_corrupt_rate(LineKind kind) const noexcept {
    switch (kind) {
        case LineKind::data: return corrupt_rate_;
        case LineKind::status: return corrupt_status_rate_;
        case LineKind::timestamp: return corrupt_timestamp_rate_;
        case LineKind::info: return corrupt_info_rate_;
    }
    return 0.0;
}

void Utm30lxDevice::set_truncate_rate(double f) { truncate_rate_ = std::clamp(f, 0.0, 1.0); }
void Utm30lxDevice::set_missing_empty_line_rate(double f) { missing_empty_line_rate_ = std::clamp(f, 0.0, 1.0); }
void Utm30lxDevice::set_intensity_quirk(bool on) { intensity_quirk_ = on; }

void Utm30lxDevice::apply_scheduled(const ScheduledFault& f, std::int64_t t_ns) {
    switch (f.kind) {
        case TimedFault::stall: do_stall(f.duration_ms, t_ns); break;
        case TimedFault::unplug:
            if (unplugged_) return;  // already gone: nothing to carry out
            do_unplug(f.duration_ms, t_ns);
            break;
        case TimedFault::hwfault: do_hw_fault(f.code, f.duration_ms, t_ns); break;
        case TimedFault::freeze: do_freeze(f.duration_ms, t_ns); break;
    }
    ++counters_.scheduled_faults_applied;
}

void Utm30lxDevice::clear_faults(std::int64_t now_ns) {
    advance(now_ns);
    corrupt_rate_ = 0;
    drop_rate_ = 0;
    trouble_ = false;
    corrupt_status_rate_ = 0;
    corrupt_timestamp_rate_ = 0;
    corrupt_info_rate_ = 0;
    truncate_rate_ = 0;
    missing_empty_line_rate_ = 0;
    intensity_quirk_ = false;
    stall_until_ns_ = std::min(stall_until_ns_, now_ns);
    freeze_until_ns_ = std::min(freeze_until_ns_, now_ns);
    if (hw_code_ != 0) {
        hw_code_ = 0;
        hw_then_code_ = 0;
        hw_recovery_pending_ = true;
    }
}

}  // namespace r2d::sim
