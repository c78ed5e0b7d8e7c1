// The network sandbox r2dlidard-generator derives from the configuration: families, the IP
// address allow list, host names through /etc/hosts only, the refusals, and the drop-in text.
#include "r2d/daemon/sandbox.hpp"

#include <catch2/catch.hpp>

#include <string>
#include <vector>

using namespace r2d::daemon;

namespace {

const char* const kHosts =
    "127.0.0.1\tlocalhost\n"
    "::1 localhost ip6-localhost  # loopback\n"
    "192.0.2.10 lidar.lan LIDAR-ALIAS\n"
    "2001:db8::7 ptu6.lan\n"
    "192.0.2.20 dual.lan\n"
    "2001:db8::20 dual.lan\n"
    "192.0.2.20 dual.lan\n"   // a repeat adds nothing
    "not-an-address bogus.lan\n"
    "# 192.0.2.99 commented.lan\n";

DaemonConfig parse(const std::string& text) {
    auto r = parse_daemon_config(text, "f.toml");
    if (!r) FAIL(r.error().message);
    return *r;
}

struct Row {
    const char* name;
    const char* toml;
    const char* families;
    std::vector<std::string> allow;
    std::size_t problems;
};

}  // namespace

TEST_CASE("families and allow list follow the configured devices and listeners", "[daemon][sandbox]") {
    const HostsFile hosts = HostsFile::parse(kHosts);
    const Row rows[] = {
        {"serial only (the robot's defaults)", "", "AF_UNIX AF_NETLINK", {}, 0},
        {"both devices on IPv4", "[lidar]\ndevice = \"tcp://192.0.2.10:10940\"\n[ptu]\ndevice = \"tcp://192.0.2.11:4000\"\n",
         "AF_UNIX AF_INET", {"localhost", "192.0.2.10", "192.0.2.11"}, 0},
        {"one TCP device, one serial", "[lidar]\ndevice = \"tcp://192.0.2.10:10940\"\n", "AF_UNIX AF_INET AF_NETLINK",
         {"localhost", "192.0.2.10"}, 0},
        {"IPv6 device", "[ptu]\ndevice = \"tcp://[2001:db8::5]:4000\"\n", "AF_UNIX AF_INET6 AF_NETLINK",
         {"localhost", "2001:db8::5"}, 0},
        {"v4-mapped IPv6: the packets carry the IPv4 address", "[ptu]\ndevice = \"tcp://[::ffff:192.0.2.30]:4000\"\n",
         "AF_UNIX AF_INET6 AF_NETLINK", {"localhost", "192.0.2.30"}, 0},
        {"the simulator on 127.0.0.1", "[lidar]\ndevice = \"tcp://127.0.0.1:10940\"\n[ptu]\ndevice = \"tcp://127.0.0.1:4000\"\n",
         "AF_UNIX AF_INET", {"localhost"}, 0},
        {"localhost by name: either family", "[lidar]\ndevice = \"tcp://localhost:10940\"\n[ptu]\ndevice = \"tcp://[::1]:4000\"\n",
         "AF_UNIX AF_INET AF_INET6", {"localhost"}, 0},
        {"host names from /etc/hosts, case-insensitive",
         "[lidar]\ndevice = \"tcp://Lidar.LAN:10940\"\n[ptu]\ndevice = \"tcp://ptu6.lan:4000\"\n", "AF_UNIX AF_INET AF_INET6",
         {"localhost", "192.0.2.10", "2001:db8::7"}, 0},
        {"a name with both families, listed twice", "[lidar]\ndevice = \"tcp://dual.lan:10940\"\n",
         "AF_UNIX AF_INET AF_INET6 AF_NETLINK", {"localhost", "192.0.2.20", "2001:db8::20"}, 0},
        {"a name not in /etc/hosts is refused", "[lidar]\ndevice = \"tcp://commented.lan:10940\"\n[ptu]\ndevice = \"tcp://bogus.lan:4000\"\n",
         "AF_UNIX", {}, 2},
        {"a loopback listener", "[control]\ntcp = \"127.0.0.1:9000\"\n", "AF_UNIX AF_INET AF_NETLINK", {"localhost"}, 0},
        {"a listener on localhost binds 127.0.0.1", "[control]\ntcp = \"localhost:9000\"\n", "AF_UNIX AF_INET AF_NETLINK",
         {"localhost"}, 0},
        {"an IPv6 loopback listener", "[control]\ntcp = \"[::1]:9000\"\n", "AF_UNIX AF_INET6 AF_NETLINK", {"localhost"}, 0},
        {"a remote listener: clients from anywhere",
         "[lidar]\ndevice = \"tcp://192.0.2.10:10940\"\n[control]\ntcp = \"0.0.0.0:9000\"\nallow_remote = true\n",
         "AF_UNIX AF_INET AF_NETLINK", {"any"}, 0},
        {"a remote IPv6 listener", "[control]\ntcp = \"[2001:db8::1]:9000\"\nallow_remote = true\n",
         "AF_UNIX AF_INET6 AF_NETLINK", {"any"}, 0},
    };
    for (const Row& row : rows) {
        INFO(row.name);
        const NetworkSandbox s = network_sandbox(parse(row.toml), hosts);
        CHECK(s.families() == row.families);
        CHECK(s.allow == row.allow);
        CHECK(s.problems.size() == row.problems);
        // Every endpoint is accounted for: two devices plus the listener, refused or allowed.
        const std::size_t endpoints = 2 + (parse(row.toml).control.tcp ? 1 : 0);
        CHECK(s.reasons.size() + s.problems.size() == endpoints);
    }
}

TEST_CASE("a refused host name says why and what to do", "[daemon][sandbox]") {
    const NetworkSandbox s = network_sandbox(parse("[lidar]\ndevice = \"tcp://lidar.example:10940\"\n"), HostsFile::parse(""));
    REQUIRE(s.problems.size() == 1);
    CHECK_THAT(s.problems[0], Catch::StartsWith("lidar.device tcp://lidar.example:10940: the host name 'lidar.example' "
                                                "is not in /etc/hosts"));
    CHECK_THAT(s.problems[0], Catch::Contains("does not ask DNS"));
    CHECK_THAT(s.problems[0], Catch::Contains("IPAddressAllow="));
    // The serial PTU still gets its hotplug, and no IP family is opened for a name left out.
    CHECK(s.families() == "AF_UNIX AF_NETLINK");
    CHECK(s.allow.empty());
}

TEST_CASE("an unreadable configuration gives the unit's strict defaults", "[daemon][sandbox]") {
    auto bad = parse_daemon_config("[lidar]\ndevice = \"udp://x:1\"\n", "/etc/r2dlidard/r2dlidard.toml");
    REQUIRE_FALSE(bad);
    const NetworkSandbox s = fallback_network_sandbox(bad.error().message);
    CHECK(s.families() == "AF_UNIX AF_NETLINK");
    CHECK(s.allow.empty());
    REQUIRE(s.problems.size() == 1);
    CHECK_THAT(s.problems[0], Catch::StartsWith("/etc/r2dlidard/r2dlidard.toml:2:10: key 'lidar.device': "));
    CHECK_THAT(s.problems[0], Catch::Contains("systemctl daemon-reload"));
}

TEST_CASE("the drop-in resets and sets both lists", "[daemon][sandbox]") {
    const HostsFile hosts = HostsFile::parse(kHosts);
    const std::string tcp = render_network_dropin(
        network_sandbox(parse("[lidar]\ndevice = \"tcp://lidar.lan:10940\"\n"), hosts), "/etc/r2dlidard/r2dlidard.toml");
    CHECK_THAT(tcp, Catch::StartsWith("# Written by r2dlidard-generator from /etc/r2dlidard/r2dlidard.toml "));
    CHECK_THAT(tcp, Catch::Contains("#   lidar.device tcp://lidar.lan:10940: 192.0.2.10 (/etc/hosts)\n"));
    CHECK_THAT(tcp, Catch::Contains("#   ptu.device /dev/r2dlidard/ptu: serial; USB hotplug reads uevents (AF_NETLINK)\n"));
    CHECK_THAT(tcp, Catch::EndsWith("[Service]\n"
                                    "RestrictAddressFamilies=\n"
                                    "RestrictAddressFamilies=AF_UNIX AF_INET AF_NETLINK\n"
                                    "IPAddressDeny=any\n"
                                    "IPAddressAllow=\n"
                                    "IPAddressAllow=localhost 192.0.2.10\n"));
    // No IP traffic at all: the allow list is only reset, so IPAddressDeny=any blocks everything.
    const std::string serial = render_network_dropin(network_sandbox(DaemonConfig{}, hosts), "f.toml");
    CHECK_THAT(serial, Catch::EndsWith("RestrictAddressFamilies=AF_UNIX AF_NETLINK\nIPAddressDeny=any\nIPAddressAllow=\n"));
    const std::string refused = render_network_dropin(fallback_network_sandbox("f.toml: cannot open the file"), "f.toml");
    CHECK_THAT(refused, Catch::Contains("# PROBLEM: f.toml: cannot open the file: using the unit's defaults"));
}

TEST_CASE("/etc/hosts lookups", "[daemon][sandbox]") {
    const HostsFile hosts = HostsFile::parse(kHosts);
    CHECK(hosts.lookup("localhost") == std::vector<std::string>{"127.0.0.1", "::1"});
    CHECK(hosts.lookup("lidar-alias") == std::vector<std::string>{"192.0.2.10"});
    CHECK(hosts.lookup("dual.lan") == std::vector<std::string>{"192.0.2.20", "2001:db8::20"});
    CHECK(hosts.lookup("bogus.lan").empty());      // its address field is not an address
    CHECK(hosts.lookup("commented.lan").empty());
    CHECK(hosts.lookup("loopback").empty());       // comment text is no name
    CHECK(hosts.lookup("lidar").empty());          // no domain search: the generator must not guess
}
