#include "r2d/daemon/hotplug.hpp"

#include "r2d/common/log.hpp"

#include <boost/asio/post.hpp>

// libusb.h declares zero-size arrays (a C idiom) that -Wpedantic rejects in C++.
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wpedantic"
#include <libusb.h>
#pragma GCC diagnostic pop

#include <sys/stat.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <charconv>
#include <cstring>
#include <exception>
#include <mutex>
#include <system_error>
#include <thread>

namespace r2d::daemon {

namespace {

std::string hex4(std::uint16_t v) {
    static constexpr char kDigits[] = "0123456789abcdef";
    std::string s(4, '0');
    for (int i = 3; i >= 0; --i) {
        s[static_cast<std::size_t>(i)] = kDigits[v & 0xf];
        v = static_cast<std::uint16_t>(v >> 4);
    }
    return s;
}

std::optional<std::uint16_t> parse_hex4(std::string_view s) noexcept {
    if (s.size() != 4) return std::nullopt;
    unsigned v = 0;
    const auto [end, ec] = std::from_chars(s.data(), s.data() + s.size(), v, 16);
    if (ec != std::errc{} || end != s.data() + s.size()) return std::nullopt;
    return static_cast<std::uint16_t>(v);
}

std::string libusb_text(int code) {
    return std::string(libusb_error_name(code)) + " (" + libusb_strerror(code) + ")";
}

}  // namespace

std::string to_string(UsbId id) { return hex4(id.vendor_id) + ":" + hex4(id.product_id); }

std::optional<UsbId> parse_usb_id(std::string_view text) noexcept {
    if (text.size() != 9 || text[4] != ':') return std::nullopt;
    const auto vendor = parse_hex4(text.substr(0, 4));
    const auto product = parse_hex4(text.substr(5, 4));
    if (!vendor || !product) return std::nullopt;
    return UsbId{*vendor, *product};
}

std::string_view to_string(UsbRole role) noexcept {
    switch (role) {
        case UsbRole::lidar: return "lidar";
        case UsbRole::serial_adapter: return "serial_adapter";
    }
    return "?";
}

std::vector<UsbMatch> default_usb_matches() {
    return {
        {{0x15d1, 0x0000}, UsbRole::lidar, "Hokuyo UTM-30LX"},
        {{0x0403, 0x6001}, UsbRole::serial_adapter, "FTDI FT232R"},
        {{0x0403, 0x6010}, UsbRole::serial_adapter, "FTDI FT2232"},
        {{0x0403, 0x6011}, UsbRole::serial_adapter, "FTDI FT4232"},
        {{0x0403, 0x6014}, UsbRole::serial_adapter, "FTDI FT232H"},
        {{0x0403, 0x6015}, UsbRole::serial_adapter, "FTDI FT-X"},
        {{0x067b, 0x2303}, UsbRole::serial_adapter, "Prolific PL2303"},
        {{0x10c4, 0xea60}, UsbRole::serial_adapter, "Silicon Labs CP210x"},
        {{0x1a86, 0x7523}, UsbRole::serial_adapter, "WCH CH340"},
    };
}

const UsbMatch* match_usb_device(const std::vector<UsbMatch>& matches, UsbId id) noexcept {
    for (const UsbMatch& m : matches)
        if (m.id == id) return &m;
    return nullptr;
}

std::string describe(const HotplugEvent& e) {
    return std::string(e.kind == HotplugEvent::Kind::arrived ? "arrived: " : "left: ") + e.label + " " +
           to_string(e.id) + " at bus " + std::to_string(e.bus) + " address " + std::to_string(e.address) +
           (e.present_at_start ? " (present at start)" : "");
}

std::string HotplugStatus::describe() const {
    if (!available) return "unavailable: " + reason;
    return "available: " + std::to_string(present.size()) + " watched device" + (present.size() == 1 ? "" : "s") +
           " present";
}

std::optional<HotplugEvent> UsbDeviceTracker::arrived(UsbId id, std::uint8_t bus, std::uint8_t address,
                                                      bool present_at_start) {
    const UsbMatch* m = match_usb_device(matches_, id);
    if (!m) {
        ++ignored_;
        return std::nullopt;
    }
    std::erase_if(present_, [&](const HotplugEvent& p) { return p.bus == bus && p.address == address; });
    HotplugEvent e;
    e.kind = HotplugEvent::Kind::arrived;
    e.id = m->id;
    e.role = m->role;
    e.label = m->label;
    e.bus = bus;
    e.address = address;
    e.present_at_start = present_at_start;
    present_.push_back(e);
    ++arrivals_;
    return e;
}

std::optional<HotplugEvent> UsbDeviceTracker::left(std::uint8_t bus, std::uint8_t address) {
    const auto it = std::find_if(present_.begin(), present_.end(),
                                 [&](const HotplugEvent& p) { return p.bus == bus && p.address == address; });
    if (it == present_.end()) {
        ++ignored_;
        return std::nullopt;
    }
    HotplugEvent e = *it;
    e.kind = HotplugEvent::Kind::left;
    e.present_at_start = false;
    present_.erase(it);
    ++departures_;
    return e;
}

struct HotplugMonitor::Impl : std::enable_shared_from_this<HotplugMonitor::Impl> {
    Impl(boost::asio::io_context& io_, HotplugOptions o, Callback cb)
        : io(io_), options(std::move(o)), tracker(options.matches), on_event(std::move(cb)) {}

    boost::asio::io_context& io;
    const HotplugOptions options;
    r2d::log::Logger log{"hotplug"};
    r2d::log::Throttle throttle{std::chrono::seconds(10)};

    mutable std::mutex mutex;  ///< guards available, reason, tracker, on_event, delivering, stopped
    bool available_ = false;
    std::string reason;
    UsbDeviceTracker tracker;
    Callback on_event;
    bool delivering = true;  ///< false once stop() began: posted events are dropped
    bool stopped = false;
    bool registering = false;  ///< arrivals now are the devices present at start

    libusb_context* ctx = nullptr;
    libusb_hotplug_callback_handle handle{};
    bool registered = false;
    std::thread thread;
    std::atomic<bool> stop_flag{false};

    void set_unavailable(const std::string& why) {
        {
            std::lock_guard lock(mutex);
            available_ = false;
            reason = why;
            tracker.clear();
        }
        log.warn("USB hotplug unavailable: " + why + "; devices are found by the drivers' periodic retry");
    }

    void begin() {
        if (!options.enabled) {
            set_unavailable("disabled by configuration");
            return;
        }
        struct stat sb{};
        if (::stat(options.usbfs_path.c_str(), &sb) != 0) {
            set_unavailable("no " + options.usbfs_path + " (" + std::strerror(errno) +
                            "): libusb can see no USB device here");
            return;
        }
        if (!S_ISDIR(sb.st_mode)) {
            set_unavailable(options.usbfs_path + " is not a directory: libusb can see no USB device here");
            return;
        }
        if (const int r = libusb_init(&ctx); r != LIBUSB_SUCCESS) {
            ctx = nullptr;
            set_unavailable("libusb_init failed: " + libusb_text(r));
            return;
        }
        if (!libusb_has_capability(LIBUSB_CAP_HAS_HOTPLUG)) {
            release();
            set_unavailable("this libusb has no hotplug support (LIBUSB_CAP_HAS_HOTPLUG)");
            return;
        }
        {
            std::lock_guard lock(mutex);
            available_ = true;
            reason.clear();
            registering = true;
        }
        // ENUMERATE: the devices already plugged in are reported first, in this thread.
        const int r = libusb_hotplug_register_callback(
            ctx, static_cast<libusb_hotplug_event>(LIBUSB_HOTPLUG_EVENT_DEVICE_ARRIVED | LIBUSB_HOTPLUG_EVENT_DEVICE_LEFT),
            LIBUSB_HOTPLUG_ENUMERATE, LIBUSB_HOTPLUG_MATCH_ANY, LIBUSB_HOTPLUG_MATCH_ANY, LIBUSB_HOTPLUG_MATCH_ANY,
            &Impl::on_libusb_event, this, &handle);
        {
            std::lock_guard lock(mutex);
            registering = false;
        }
        if (r != LIBUSB_SUCCESS) {
            release();
            set_unavailable("libusb_hotplug_register_callback failed: " + libusb_text(r));
            return;
        }
        registered = true;
        try {
            thread = std::thread([this] { run_events(); });
        } catch (const std::system_error& e) {
            release();
            set_unavailable(std::string("cannot start the USB event thread: ") + e.what());
            return;
        }
        std::string ids;
        for (const UsbMatch& m : options.matches) ids += (ids.empty() ? "" : " ") + to_string(m.id);
        log.info("USB hotplug: watching " + (ids.empty() ? std::string("nothing") : ids) + "; " + status().describe());
    }

    /// The event thread: libusb delivers hotplug callbacks from inside its event handling.
    void run_events() noexcept {
        const auto us = std::chrono::duration_cast<std::chrono::microseconds>(options.event_wait).count();
        int failures = 0;
        while (!stop_flag.load()) {
            timeval tv{};
            tv.tv_sec = static_cast<decltype(tv.tv_sec)>(us / 1'000'000);
            tv.tv_usec = static_cast<decltype(tv.tv_usec)>(us % 1'000'000);
            const int r = libusb_handle_events_timeout_completed(ctx, &tv, nullptr);
            if (r == LIBUSB_SUCCESS || r == LIBUSB_ERROR_INTERRUPTED || r == LIBUSB_ERROR_TIMEOUT) {
                failures = 0;
                continue;
            }
            // Never a busy loop on a persistent failure; after a run of them, give up honestly.
            throttle.log(log, r2d::log::Level::warn, "events", "libusb event handling failed: " + libusb_text(r));
            if (++failures >= 10) {
                set_unavailable("libusb event handling failed: " + libusb_text(r));
                return;
            }
            std::this_thread::sleep_for(std::chrono::milliseconds(100));
        }
    }

    static int LIBUSB_CALL on_libusb_event(libusb_context*, libusb_device* device, libusb_hotplug_event event,
                                           void* user) noexcept {
        try {
            static_cast<Impl*>(user)->handle_event(device, event);
        } catch (...) {
            // An allocation failure here must not unwind through libusb's C frames.
        }
        return 0;  // stay registered
    }

    void handle_event(libusb_device* device, libusb_hotplug_event event) {
        const std::uint8_t bus = libusb_get_bus_number(device);
        const std::uint8_t address = libusb_get_device_address(device);
        std::optional<HotplugEvent> e;
        {
            std::lock_guard lock(mutex);
            if (!available_) return;
            if (event == LIBUSB_HOTPLUG_EVENT_DEVICE_ARRIVED) {
                libusb_device_descriptor d{};
                if (libusb_get_device_descriptor(device, &d) != LIBUSB_SUCCESS) tracker.unreadable();
                else e = tracker.arrived(UsbId{d.idVendor, d.idProduct}, bus, address, registering);
            } else {
                // Known by where it was: libusb cannot always read a departed device's descriptor.
                e = tracker.left(bus, address);
            }
        }
        if (e) post(*e);
    }

    void post(const HotplugEvent& e) {
        boost::asio::post(io, [self = shared_from_this(), e] { self->deliver(e); });
    }

    /// On the io thread.
    void deliver(const HotplugEvent& e) {
        Callback cb;
        {
            std::lock_guard lock(mutex);
            if (!delivering) return;
            cb = on_event;
        }
        log.info("USB " + describe(e));
        if (!cb) return;
        try {
            cb(e);
        } catch (const std::exception& ex) {
            log.error(std::string("hotplug callback threw: ") + ex.what());
        } catch (...) {
            log.error("hotplug callback threw");
        }
    }

    HotplugStatus status() const {
        std::lock_guard lock(mutex);
        HotplugStatus s;
        s.available = available_;
        s.reason = reason;
        if (available_) s.present = tracker.present();
        s.arrivals = tracker.arrivals();
        s.departures = tracker.departures();
        s.ignored = tracker.ignored();
        return s;
    }

    /// Ends the thread and the libusb context.
    void release() noexcept {
        if (thread.joinable()) {
            stop_flag.store(true);
            libusb_interrupt_event_handler(ctx);
            thread.join();
        }
        if (ctx) {
            if (registered) libusb_hotplug_deregister_callback(ctx, handle);
            registered = false;
            libusb_exit(ctx);
            ctx = nullptr;
        }
    }

    void stop() noexcept {
        {
            std::lock_guard lock(mutex);
            if (stopped) return;
            stopped = true;
            delivering = false;
        }
        release();
        std::lock_guard lock(mutex);
        available_ = false;
        reason = "stopped";
        tracker.clear();
        on_event = nullptr;
    }
};

HotplugMonitor::HotplugMonitor(boost::asio::io_context& io, HotplugOptions options, Callback on_event)
    : impl_(std::make_shared<Impl>(io, std::move(options), std::move(on_event))) {
    try {
        impl_->begin();
    } catch (const std::exception& e) {
        impl_->release();
        impl_->set_unavailable(std::string("internal error: ") + e.what());
    }
}

HotplugMonitor::~HotplugMonitor() { impl_->stop(); }

void HotplugMonitor::stop() { impl_->stop(); }

void HotplugMonitor::inject(const HotplugEvent& event) { impl_->post(event); }

bool HotplugMonitor::available() const { return impl_->status().available; }

HotplugStatus HotplugMonitor::status() const { return impl_->status(); }

}  // namespace r2d::daemon
