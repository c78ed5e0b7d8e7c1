// USB hotplug for r2dlidard: watches the arrival and departure of the Hokuyo UTM-30LX and of the
// USB-serial adapters the PTU-D48E may sit behind, so that a re-plugged device is picked up at
// once (the daemon calls the driver's retry_now()) instead of at the end of its backoff wait.
//
// libusb delivers hotplug events only from its event handling. The monitor runs that on a
// dedicated thread (libusb_handle_events_timeout_completed, woken by
// libusb_interrupt_event_handler to stop) rather than feeding libusb's pollfds to Asio: the
// thread is libusb's documented model, it needs no pollfd add/remove bookkeeping, and whatever
// libusb does (its udev monitor, sysfs reads) can never stall the capture path on the io
// thread. The thread only matches the device's VID:PID and posts the event to the io_context.
//
// Where libusb cannot see devices (no /dev/bus/usb in a container or CI, libusb_init fails, no
// hotplug capability) the monitor is "unavailable: <reason>": nothing runs, nothing throws, and
// the daemon relies on the drivers' own periodic retry (backoff up to backoff_max, forever),
// which is also what finds TCP devices. No other retry helper is needed.
//
// Use (on the daemon's io thread):
//
//   HotplugMonitor usb(io, options, [&](const HotplugEvent& e) {
//       if (e.kind != HotplugEvent::Kind::arrived) return;  // a loss shows up in the driver itself
//       if (e.role == UsbRole::lidar) lidar.retry_now(); else ptu.retry_now();
//   });
//
// The USB device arrives before udev has created its tty node (/dev/ttyACM0 and the
// /dev/r2dlidard/ symlink follow when the kernel driver binds), so the first open may fail;
// retry_now() resets the backoff, and the next attempt comes backoff_initial later.
#pragma once

#include <boost/asio/io_context.hpp>

#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace r2d::daemon {

/// A USB vendor and product id.
struct UsbId {
    std::uint16_t vendor_id = 0;
    std::uint16_t product_id = 0;
    bool operator==(const UsbId&) const = default;
};
/// "0403:6001": four lower-case hex digits each.
[[nodiscard]] std::string to_string(UsbId id);
/// Parses "VVVV:PPPP" (exactly four hex digits each, either case); nullopt otherwise.
[[nodiscard]] std::optional<UsbId> parse_usb_id(std::string_view text) noexcept;

/// Which driver a matching device concerns.
enum class UsbRole : std::uint8_t {
    lidar,           ///< the UTM-30LX itself (CDC-ACM)
    serial_adapter,  ///< a USB-serial adapter, presumably the PTU's
};
[[nodiscard]] std::string_view to_string(UsbRole role) noexcept;

/// One entry of the watch list.
struct UsbMatch {
    UsbId id;
    UsbRole role = UsbRole::serial_adapter;
    std::string label;  ///< for logs and status, e.g. "FTDI FT232R"
};

/// The Hokuyo UTM-30LX (15d1:0000) and the common USB-serial adapters: FTDI 0403:6001, 6010,
/// 6011, 6014, 6015; Prolific 067b:2303; Silicon Labs CP210x 10c4:ea60; WCH CH340 1a86:7523.
[[nodiscard]] std::vector<UsbMatch> default_usb_matches();

/// The first entry of `matches` with `id`, or nullptr.
[[nodiscard]] const UsbMatch* match_usb_device(const std::vector<UsbMatch>& matches, UsbId id) noexcept;

/// A matching device arrived or left.
struct HotplugEvent {
    enum class Kind : std::uint8_t { arrived, left };
    Kind kind = Kind::arrived;
    UsbId id;
    UsbRole role = UsbRole::serial_adapter;
    std::string label;
    std::uint8_t bus = 0;
    std::uint8_t address = 0;
    /// An arrival reported while the monitor started: the device was already plugged in.
    bool present_at_start = false;
};
[[nodiscard]] std::string describe(const HotplugEvent& event);  ///< "arrived: FTDI FT232R 0403:6001 at bus 1 address 7"

/// The monitor's bookkeeping without libusb: which watched devices are plugged in, and what an
/// arrival or a departure at a bus address means. Not thread-safe (the monitor locks it).
class UsbDeviceTracker {
public:
    explicit UsbDeviceTracker(std::vector<UsbMatch> matches) : matches_(std::move(matches)) {}

    /// A device `id` appeared at `bus`/`address`: the event when it is watched, else nullopt
    /// (counted as ignored). A stale entry at the same address (a missed departure) is replaced.
    std::optional<HotplugEvent> arrived(UsbId id, std::uint8_t bus, std::uint8_t address, bool present_at_start);
    /// The device at `bus`/`address` left: the event naming what had arrived there, or nullopt
    /// when nothing watched was there (counted as ignored). libusb numbers a re-plugged device
    /// anew, so the address identifies one plug-in.
    std::optional<HotplugEvent> left(std::uint8_t bus, std::uint8_t address);
    /// A device whose descriptor could not be read: counted as ignored.
    void unreadable() noexcept { ++ignored_; }

    [[nodiscard]] const std::vector<UsbMatch>& matches() const noexcept { return matches_; }
    [[nodiscard]] const std::vector<HotplugEvent>& present() const noexcept { return present_; }
    [[nodiscard]] std::uint64_t arrivals() const noexcept { return arrivals_; }
    [[nodiscard]] std::uint64_t departures() const noexcept { return departures_; }
    [[nodiscard]] std::uint64_t ignored() const noexcept { return ignored_; }
    void clear() noexcept { present_.clear(); }

private:
    std::vector<UsbMatch> matches_;
    std::vector<HotplugEvent> present_;
    std::uint64_t arrivals_ = 0, departures_ = 0, ignored_ = 0;
};

struct HotplugOptions {
    std::vector<UsbMatch> matches = default_usb_matches();
    /// False: the monitor is unavailable ("disabled by configuration") and touches no libusb.
    bool enabled = true;
    /// Without this directory libusb can see no device (typically a container): unavailable.
    std::string usbfs_path = "/dev/bus/usb";
    /// Longest single wait of the event thread; a backstop for stop(), which normally wakes it
    /// at once through libusb_interrupt_event_handler.
    std::chrono::milliseconds event_wait{500};
};

/// What the monitor can do and has seen. Coherent: `available` with an empty `reason`, or not
/// available with a reason; `present` only ever filled while available.
struct HotplugStatus {
    bool available = false;
    std::string reason;                  ///< why unavailable (empty while available)
    std::vector<HotplugEvent> present;   ///< matching devices plugged in now (their arrivals)
    std::uint64_t arrivals = 0;          ///< matching arrivals, including those present at start
    std::uint64_t departures = 0;        ///< matching departures
    std::uint64_t ignored = 0;           ///< events of devices not on the watch list
    /// "available: 2 watched devices present" or "unavailable: <reason>".
    [[nodiscard]] std::string describe() const;
};

/// Watches USB arrivals and departures of the devices on the watch list and calls `on_event` on
/// the io_context's thread for each. Construct, stop() and destroy it on the io thread or while
/// the io_context is not running; status() from any thread; the io_context must outlive it. The
/// constructor never throws for a lack of USB: the monitor is then unavailable (status().reason
/// says why, and it is logged).
class HotplugMonitor {
public:
    using Callback = std::function<void(const HotplugEvent&)>;

    HotplugMonitor(boost::asio::io_context& io, HotplugOptions options, Callback on_event);
    ~HotplugMonitor();
    HotplugMonitor(const HotplugMonitor&) = delete;
    HotplugMonitor& operator=(const HotplugMonitor&) = delete;

    /// Ends the event thread (joined before returning) and releases libusb. No callback runs
    /// after it returns: events already posted but not yet run are dropped. Idempotent.
    void stop();

    /// Delivers `event` to the callback on the io thread as if libusb had reported it, whether
    /// or not the monitor is available: for the daemon's tests of what a re-plug does (CI has no
    /// USB) and for other event sources. Not counted in status(). Any thread; dropped after stop().
    void inject(const HotplugEvent& event);

    [[nodiscard]] bool available() const;
    [[nodiscard]] HotplugStatus status() const;

    struct Impl;

private:
    std::shared_ptr<Impl> impl_;
};

}  // namespace r2d::daemon
