#include "r2d/sim/ptu_server.hpp"

#include "device_link.hpp"
#include "r2d/sim/ptu_control.hpp"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <stdexcept>
#include <termios.h>
#include <vector>

namespace r2d::sim {

namespace asio = boost::asio;

std::string ptu_truth_json_line(const PtuDevice& device, std::int64_t sim_ns, std::int64_t host_ns) {
    const PtuAxisSample pan = device.sample(ptu::Axis::pan, sim_ns);
    const PtuAxisSample tilt = device.sample(ptu::Axis::tilt, sim_ns);
    nlohmann::ordered_json j;
    j["host_ns"] = host_ns;
    j["pan_counts"] = pan.counts;
    j["tilt_counts"] = tilt.counts;
    j["pan_rad"] = device.pan_rad_at(sim_ns);
    j["tilt_rad"] = device.tilt_rad_at(sim_ns);
    j["pan_vel_pos_per_s"] = pan.velocity_pos_per_s;
    j["tilt_vel_pos_per_s"] = tilt.velocity_pos_per_s;
    j["sim_ns"] = sim_ns;
    return j.dump();
}

struct PtuServer::Impl {
    Impl(asio::io_context& io, PtuDevice& dev, const PtuServerOptions& opt, std::chrono::steady_clock::time_point ep)
        : device(dev), options(opt), clock(io, dev, ep, [this](PtuChunk& c) { dispatch(c); }),
          link(io, link_options(opt), link_hooks(), "sim.ptu"), truth_timer(io) {}

    static detail::DeviceLinkOptions link_options(const PtuServerOptions& opt) {
        detail::DeviceLinkOptions o = detail::link_endpoints(opt);
        o.pty_baud = B9600;
        o.read_buffer_bytes = 1024;
        o.device_name = "PTU";
        // An RS-232 port delivers nothing to a program that was not there to receive it.
        o.hold_pty_slave = false;
        return o;
    }
    detail::DeviceLinkHooks link_hooks() {
        detail::DeviceLinkHooks h = detail::device_hooks(device, clock);
        h.received = [this](std::string_view bytes, detail::LinkSource from) {
            clock.feed(bytes, from == detail::LinkSource::tcp ? PtuLink::tcp : PtuLink::serial);
        };
        // The banner goes out on every TCP connect.
        h.tcp_accepted = [this] {
            device.connect(now_ns());
            pump();
        };
        h.pty_opened = [this] { device.serial_attached(now_ns()); };
        return h;
    }

    PtuDevice& device;
    PtuServerOptions options;
    detail::DeviceClock<PtuDevice, PtuChunk> clock;
    detail::DeviceLink link;

    asio::steady_timer truth_timer;
    std::ofstream truth;
    std::int64_t truth_next_ns = 0;
    std::int64_t truth_period_ns = 5'000'000;
    std::vector<PtuChunk> pending_chunks;

    std::int64_t now_ns() const { return clock.now_ns(); }
    std::int64_t epoch_host_ns() const {
        return std::chrono::duration_cast<std::chrono::nanoseconds>(clock.epoch().time_since_epoch()).count();
    }
    void pump() { clock.pump(); }

    void dispatch(PtuChunk& c) {
        if (detail::apply_plug_change(link, c.kind)) return;
        // Link tags: the TCP banner is for TCP only, the power-up text for the pty only.
        if (c.link != PtuLink::tcp) link.write_pty(c.bytes);
        if (c.link != PtuLink::serial) link.write_tcp(c.bytes);
    }

    // ---- truth ---------------------------------------------------------------------------
    void truth_arm() {
        if (clock.stopped() || !truth.is_open()) return;
        truth_timer.expires_at(clock.epoch() + std::chrono::nanoseconds(truth_next_ns));
        truth_timer.async_wait([this](const boost::system::error_code& ec) {
            if (ec || clock.stopped()) return;
            const std::int64_t now = now_ns();
            // Each line is the exact state at its own instant k * period, however late the timer.
            device.poll(now).swap(pending_chunks);
            for (PtuChunk& c : pending_chunks) dispatch(c);
            pending_chunks.clear();
            while (truth_next_ns <= now) {
                truth << ptu_truth_json_line(device, truth_next_ns, epoch_host_ns() + truth_next_ns) << '\n';
                truth_next_ns += truth_period_ns;
            }
            truth.flush();
            clock.arm();
            truth_arm();
        });
    }

    void stop() {
        if (clock.stopped()) return;
        clock.stop();
        truth_timer.cancel();
        link.close_all();
        if (truth.is_open()) truth.close();
    }
};

PtuServer::PtuServer(asio::io_context& io, PtuDevice& device, const PtuServerOptions& options,
                     std::chrono::steady_clock::time_point epoch)
    : impl_(std::make_unique<Impl>(io, device, options, epoch)) {
    try {
        if (options.truth_path) {
            impl_->truth.open(*options.truth_path, std::ios::out | std::ios::trunc);
            if (!impl_->truth) throw std::runtime_error("cannot write the PTU truth file " + *options.truth_path);
            impl_->truth_period_ns = std::max<std::int64_t>(
                1'000'000, static_cast<std::int64_t>(std::llround(options.truth_period_ms * 1e6)));
            impl_->truth_next_ns = std::max<std::int64_t>(0, impl_->now_ns());
        }
        impl_->link.open_all();
    } catch (...) {
        impl_->stop();
        throw;
    }
    impl_->pump();
    impl_->truth_arm();
}

PtuServer::~PtuServer() { impl_->stop(); }
void PtuServer::stop() { impl_->stop(); }

std::uint16_t PtuServer::tcp_port() const { return impl_->link.tcp_port(); }

std::int64_t PtuServer::now_ns() const { return impl_->now_ns(); }
std::uint64_t PtuServer::clients() const { return impl_->link.clients(); }

std::string PtuServer::ready_fields() const {
    std::string s;
    if (impl_->options.tcp_host) s += " ptu_tcp=" + *impl_->options.tcp_host + ":" + std::to_string(tcp_port());
    if (impl_->options.pty_link) s += " ptu_pty=" + *impl_->options.pty_link;
    return s;
}

std::string PtuServer::handle_control(std::string_view line) {
    std::string reply = handle_ptu_control_request(line, impl_->device, impl_->now_ns(), impl_->link.clients());
    impl_->pump();
    return reply;
}

}  // namespace r2d::sim
