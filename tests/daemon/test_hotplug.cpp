// The USB hotplug monitor: the VID:PID list and its parsing, the bookkeeping of arrivals and
// departures, and the monitor's life cycle with and without libusb access. The machine running
// the tests decides which real path it sees (a container has no /dev/bus/usb); the
// unavailable paths are also forced, so both are covered everywhere.
#include "r2d/common/log.hpp"
#include "r2d/daemon/hotplug.hpp"

#include <catch2/catch.hpp>

#include <unistd.h>

#include <boost/asio/io_context.hpp>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <optional>
#include <memory>
#include <set>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

using namespace r2d::daemon;
using namespace std::chrono_literals;

namespace {

HotplugEvent event_of(UsbId id, std::uint8_t bus, std::uint8_t address) {
    HotplugEvent e;
    e.id = id;
    e.role = UsbRole::lidar;
    e.label = "injected";
    e.bus = bus;
    e.address = address;
    return e;
}

/// What every status must satisfy, whichever path the machine gives.
void check_coherent(const HotplugStatus& s, const std::vector<UsbMatch>& matches) {
    INFO(s.describe());
    if (s.available) {
        CHECK(s.reason.empty());
        CHECK(s.describe().rfind("available: ", 0) == 0);
        CHECK(s.arrivals >= s.present.size());
        CHECK(s.departures <= s.arrivals);
        std::set<std::pair<int, int>> addresses;
        for (const HotplugEvent& p : s.present) {
            CHECK(p.kind == HotplugEvent::Kind::arrived);
            const UsbMatch* m = match_usb_device(matches, p.id);
            REQUIRE(m != nullptr);  // only watched devices are reported
            CHECK(p.role == m->role);
            CHECK(p.label == m->label);
            CHECK(addresses.insert({p.bus, p.address}).second);  // one entry per plug-in
        }
    } else {
        CHECK_FALSE(s.reason.empty());
        CHECK(s.describe() == "unavailable: " + s.reason);
        CHECK(s.present.empty());
    }
}

}  // namespace

TEST_CASE("parse_usb_id takes VVVV:PPPP in hex and nothing else", "[daemon][hotplug]") {
    struct Row {
        const char* text;
        std::optional<UsbId> expected;
    };
    const std::vector<Row> rows = {
        {"15d1:0000", UsbId{0x15d1, 0x0000}},
        {"0403:6001", UsbId{0x0403, 0x6001}},
        {"10C4:EA60", UsbId{0x10c4, 0xea60}},
        {"ffff:FFFF", UsbId{0xffff, 0xffff}},
        {"", std::nullopt},
        {"0403", std::nullopt},
        {"0403:", std::nullopt},
        {":6001", std::nullopt},
        {"0403-6001", std::nullopt},
        {"403:6001", std::nullopt},
        {"0403:60011", std::nullopt},
        {"04030:6001", std::nullopt},
        {"04g3:6001", std::nullopt},
        {"0x03:6001", std::nullopt},
        {"+403:6001", std::nullopt},
        {"-403:6001", std::nullopt},
        {" 403:6001", std::nullopt},
        {"0403:6001 ", std::nullopt},
        {"0403:6001\n", std::nullopt},
    };
    for (const Row& r : rows) {
        INFO("'" << r.text << "'");
        const auto got = parse_usb_id(r.text);
        CHECK(got.has_value() == r.expected.has_value());
        if (got && r.expected) CHECK(*got == *r.expected);
    }
    for (const UsbMatch& m : default_usb_matches()) CHECK(parse_usb_id(to_string(m.id)) == m.id);
    CHECK(to_string(UsbId{0x15d1, 0}) == "15d1:0000");
    CHECK(to_string(UsbId{0x10c4, 0xea60}) == "10c4:ea60");
}

TEST_CASE("the default watch list: the UTM-30LX and the common USB-serial adapters", "[daemon][hotplug]") {
    const auto matches = default_usb_matches();
    struct Row {
        const char* id;
        std::optional<UsbRole> role;  ///< nullopt: not watched
    };
    const std::vector<Row> rows = {
        {"15d1:0000", UsbRole::lidar},
        {"0403:6001", UsbRole::serial_adapter},
        {"0403:6010", UsbRole::serial_adapter},
        {"0403:6011", UsbRole::serial_adapter},
        {"0403:6014", UsbRole::serial_adapter},
        {"0403:6015", UsbRole::serial_adapter},
        {"067b:2303", UsbRole::serial_adapter},
        {"10c4:ea60", UsbRole::serial_adapter},
        {"1a86:7523", UsbRole::serial_adapter},
        // Neighbours that must not match: another Hokuyo product, other FTDI/Prolific parts,
        // the ids swapped, nothing.
        {"15d1:0001", std::nullopt},
        {"0403:6002", std::nullopt},
        {"0403:6000", std::nullopt},
        {"067b:2304", std::nullopt},
        {"0000:15d1", std::nullopt},
        {"6001:0403", std::nullopt},
        {"1a86:7522", std::nullopt},
        {"0000:0000", std::nullopt},
    };
    for (const Row& r : rows) {
        INFO(r.id);
        const UsbMatch* m = match_usb_device(matches, *parse_usb_id(r.id));
        CHECK((m != nullptr) == r.role.has_value());
        if (m && r.role) {
            CHECK(m->role == *r.role);
            CHECK_FALSE(m->label.empty());
            CHECK(to_string(m->id) == r.id);
        }
    }
    CHECK(matches.size() == 9);
    std::set<std::string> distinct;
    for (const UsbMatch& m : matches) distinct.insert(to_string(m.id));
    CHECK(distinct.size() == matches.size());
}

TEST_CASE("a configured watch list replaces the defaults, the first entry wins", "[daemon][hotplug]") {
    const std::vector<UsbMatch> custom = {
        {{0x0403, 0x6001}, UsbRole::lidar, "a LIDAR behind an FTDI"},
        {{0x0403, 0x6001}, UsbRole::serial_adapter, "shadowed"},
        {{0x2341, 0x0043}, UsbRole::serial_adapter, "Arduino Uno"},
    };
    const UsbMatch* ftdi = match_usb_device(custom, {0x0403, 0x6001});
    REQUIRE(ftdi != nullptr);
    CHECK(ftdi->role == UsbRole::lidar);
    CHECK(ftdi->label == "a LIDAR behind an FTDI");
    CHECK(match_usb_device(custom, {0x2341, 0x0043}) != nullptr);
    CHECK(match_usb_device(custom, {0x15d1, 0x0000}) == nullptr);  // the defaults are gone
    CHECK(match_usb_device({}, {0x15d1, 0x0000}) == nullptr);
}

TEST_CASE("the tracker: arrivals, departures by address, re-plugs, foreign devices", "[daemon][hotplug]") {
    UsbDeviceTracker t(default_usb_matches());
    const auto lidar = t.arrived({0x15d1, 0x0000}, 1, 4, true);
    REQUIRE(lidar);
    CHECK(lidar->kind == HotplugEvent::Kind::arrived);
    CHECK(lidar->role == UsbRole::lidar);
    CHECK(lidar->present_at_start);
    CHECK_FALSE(t.arrived({0x046d, 0xc52b}, 1, 5, false));  // a mouse
    const auto ftdi = t.arrived({0x0403, 0x6001}, 2, 3, false);
    REQUIRE(ftdi);
    CHECK(ftdi->role == UsbRole::serial_adapter);
    CHECK(t.present().size() == 2);

    // The departure is known by its address, also without a descriptor.
    const auto gone = t.left(1, 4);
    REQUIRE(gone);
    CHECK(gone->kind == HotplugEvent::Kind::left);
    CHECK(gone->id == UsbId{0x15d1, 0x0000});
    CHECK_FALSE(gone->present_at_start);
    CHECK_FALSE(t.left(1, 4));  // already gone
    CHECK_FALSE(t.left(1, 5));  // the mouse: never watched
    // Re-plugged: the kernel numbers it anew.
    const auto back = t.arrived({0x15d1, 0x0000}, 1, 6, false);
    REQUIRE(back);
    CHECK(back->address == 6);
    // A missed departure: a new device at an address still listed replaces the stale entry.
    REQUIRE(t.arrived({0x067b, 0x2303}, 2, 3, false));
    REQUIRE(t.present().size() == 2);
    t.unreadable();

    CHECK(t.arrivals() == 4);
    CHECK(t.departures() == 1);
    CHECK(t.ignored() == 4);  // the mouse, two unknown departures, one unreadable descriptor
    const auto left = t.left(2, 3);
    REQUIRE(left);
    CHECK(left->id == UsbId{0x067b, 0x2303});
}

TEST_CASE("hotplug monitor disabled or without usbfs: unavailable with a reason, never a throw", "[daemon][hotplug]") {
    r2d::log::Capture capture;
    boost::asio::io_context io;
    int calls = 0;
    const auto count = [&](const HotplugEvent&) { ++calls; };
    const std::filesystem::path file = std::filesystem::temp_directory_path() / ("r2d-hotplug-not-a-dir-" + std::to_string(::getpid()));
    std::ofstream(file) << "x";

    struct Row {
        const char* name;
        HotplugOptions options;
        std::string reason_has;
    };
    std::vector<Row> rows(3);
    rows[0].name = "disabled";
    rows[0].options.enabled = false;
    rows[0].reason_has = "disabled by configuration";
    rows[1].name = "no usbfs";
    rows[1].options.usbfs_path = "/nonexistent/r2d/bus/usb";
    rows[1].reason_has = "no /nonexistent/r2d/bus/usb (No such file or directory)";
    rows[2].name = "usbfs is a file";
    rows[2].options.usbfs_path = file.string();
    rows[2].reason_has = "is not a directory";
    for (Row& r : rows) {
        INFO(r.name);
        std::optional<HotplugMonitor> m;
        REQUIRE_NOTHROW(m.emplace(io, r.options, count));
        const HotplugStatus s = m->status();
        CHECK_FALSE(m->available());
        CHECK(s.reason.find(r.reason_has) != std::string::npos);
        check_coherent(s, r.options.matches);
        CHECK(capture.count("USB hotplug unavailable", r2d::log::Level::warn) >= 1);
        m->stop();
        m->stop();  // idempotent
        CHECK(m->status().reason == "stopped");
        check_coherent(m->status(), r.options.matches);
        m.reset();
        capture.clear();
    }
    io.poll();
    CHECK(calls == 0);
    std::filesystem::remove(file);
}

TEST_CASE("hotplug monitor on this machine: a coherent state, a prompt stop", "[daemon][hotplug]") {
    r2d::log::Capture capture;
    boost::asio::io_context io;
    std::vector<HotplugEvent> events;
    HotplugOptions options;
    SECTION("as configured by default") {}
    SECTION("past the usbfs check, whatever libusb itself says") {
        // Where /dev/bus/usb is missing (a container) libusb_init may still succeed and watch
        // through udev: this runs the event thread and its wake-up on such machines too.
        options.usbfs_path = std::filesystem::temp_directory_path().string();
    }
    // Longer than the test may take: if stop() returns at all within the test, the interrupt
    // woke the event thread rather than the timeout.
    options.event_wait = 10min;
    std::optional<HotplugMonitor> m;
    REQUIRE_NOTHROW(m.emplace(io, options, [&](const HotplugEvent& e) { events.push_back(e); }));
    const HotplugStatus s = m->status();
    // Which path this is depends on the machine; say it, so that the log shows what was tested.
    WARN("USB hotplug on this machine: " << s.describe());
    check_coherent(s, options.matches);
    CHECK(m->available() == s.available);
    if (!s.available) CHECK(capture.count("USB hotplug unavailable", r2d::log::Level::warn) == 1);
    else CHECK(capture.count("USB hotplug: watching 15d1:0000", r2d::log::Level::info) == 1);
    io.poll();
    // Devices plugged in at start are reported as such, and only those.
    for (const HotplugEvent& e : events) {
        CHECK(e.kind == HotplugEvent::Kind::arrived);
        CHECK(e.present_at_start);
    }
    CHECK(events.size() == s.present.size());

    // Let the event thread enter its (10 min) wait before stopping it.
    std::this_thread::sleep_for(200ms);
    const auto t0 = std::chrono::steady_clock::now();
    m->stop();
    const auto took = std::chrono::steady_clock::now() - t0;
    WARN("stop() took " << std::chrono::duration_cast<std::chrono::microseconds>(took).count() << " us");
    // Anything below the 10 min wait proves the wake-up; a minute allows for any load.
    CHECK(took < 1min);
    CHECK_FALSE(m->available());
    CHECK(m->status().reason == "stopped");
    m.reset();
    io.poll();
}

TEST_CASE("hotplug monitor: injected events reach the callback on the io thread until stop", "[daemon][hotplug]") {
    r2d::log::Capture capture;
    boost::asio::io_context io;
    std::vector<HotplugEvent> events;
    HotplugOptions options;
    options.enabled = false;  // the same delivery with or without libusb
    HotplugMonitor m(io, options, [&](const HotplugEvent& e) {
        events.push_back(e);
        if (e.address == 99) throw std::runtime_error("callback failure");
    });
    m.inject(event_of({0x15d1, 0x0000}, 1, 7));
    CHECK(events.empty());  // posted, not called inline
    io.poll();
    REQUIRE(events.size() == 1);
    CHECK(events[0].address == 7);
    CHECK(capture.count("USB arrived: injected 15d1:0000 at bus 1 address 7") == 1);

    // A throwing callback is logged, and the monitor keeps delivering.
    m.inject(event_of({0x15d1, 0x0000}, 1, 99));
    m.inject(event_of({0x15d1, 0x0000}, 1, 8));
    io.restart();
    io.poll();
    CHECK(events.size() == 3);
    CHECK(capture.count("hotplug callback threw: callback failure", r2d::log::Level::error) == 1);

    // Posted before stop(), run after it: dropped.
    m.inject(event_of({0x15d1, 0x0000}, 1, 9));
    m.stop();
    m.inject(event_of({0x15d1, 0x0000}, 1, 10));
    io.restart();
    io.poll();
    CHECK(events.size() == 3);
}

TEST_CASE("hotplug monitor destroyed while its io_context is stopped", "[daemon][hotplug]") {
    r2d::log::Capture capture;
    int calls = 0;
    for (const bool enabled : {true, false}) {
        INFO("enabled " << enabled);
        boost::asio::io_context io;
        io.stop();
        {
            HotplugOptions options;
            options.enabled = enabled;
            HotplugMonitor m(io, options, [&](const HotplugEvent&) { ++calls; });
            check_coherent(m.status(), options.matches);
            m.inject(event_of({0x0403, 0x6001}, 3, 2));
        }  // destroyed with its events still queued on the stopped io_context
        io.restart();
        io.poll();  // the queued handlers run against a stopped monitor's state: nothing happens
        CHECK(calls == 0);
    }
    // And an io_context destroyed with the handlers never run.
    {
        boost::asio::io_context io;
        auto m = std::make_unique<HotplugMonitor>(io, HotplugOptions{}, [&](const HotplugEvent&) { ++calls; });
        m->inject(event_of({0x0403, 0x6001}, 3, 2));
        m.reset();
    }
    CHECK(calls == 0);
}
