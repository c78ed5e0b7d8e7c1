#include "r2d/daemon/sandbox.hpp"

#include <arpa/inet.h>
#include <netinet/in.h>

#include <algorithm>
#include <cstring>
#include <optional>
#include <sstream>

namespace r2d::daemon {

namespace {

bool iequals(std::string_view a, std::string_view b) {
    return a.size() == b.size() && std::equal(a.begin(), a.end(), b.begin(), [](char x, char y) {
               const auto lower = [](char c) { return (c >= 'A' && c <= 'Z') ? static_cast<char>(c - 'A' + 'a') : c; };
               return lower(x) == lower(y);
           });
}

/// An IP literal, classified. A v4-mapped IPv6 address (::ffff:192.0.2.1) is an AF_INET6 socket
/// whose packets are IPv4 on the wire: the firewall sees the IPv4 address.
struct IpLiteral {
    bool v6 = false;
    bool loopback = false;
    std::string wire;  ///< the address the packets carry
};

std::optional<IpLiteral> parse_ip(const std::string& text) {
    in_addr a4{};
    if (inet_pton(AF_INET, text.c_str(), &a4) == 1) return IpLiteral{false, (ntohl(a4.s_addr) >> 24) == 127, text};
    in6_addr a6{};
    if (inet_pton(AF_INET6, text.c_str(), &a6) != 1) return std::nullopt;
    if (IN6_IS_ADDR_V4MAPPED(&a6)) {
        char v4[INET_ADDRSTRLEN] = {};
        inet_ntop(AF_INET, &a6.s6_addr[12], v4, sizeof v4);
        return IpLiteral{true, a6.s6_addr[12] == 127, v4};
    }
    return IpLiteral{true, IN6_IS_ADDR_LOOPBACK(&a6) != 0, text};
}

void add_allow(NetworkSandbox& s, const std::string& entry) {
    if (std::find(s.allow.begin(), s.allow.end(), entry) == s.allow.end()) s.allow.push_back(entry);
}

/// Allows `ip`; returns what it added, for the reason line.
std::string allow_ip(NetworkSandbox& s, const IpLiteral& ip) {
    (ip.v6 ? s.af_inet6 : s.af_inet) = true;
    if (ip.loopback) {
        add_allow(s, "localhost");
        return "localhost";
    }
    add_allow(s, ip.wire);
    return ip.wire;
}

/// A TCP device at `host`: an IP literal, "localhost", or a name from /etc/hosts.
void add_device(NetworkSandbox& s, const std::string& key, const DeviceAddress& device, const HostsFile& hosts) {
    const std::string what = key + " " + device.to_string();
    if (!device.is_tcp()) {
        s.af_netlink = true;
        s.reasons.push_back(what + ": serial; USB hotplug reads uevents (AF_NETLINK)");
        return;
    }
    if (iequals(device.host, "localhost")) {
        s.af_inet = s.af_inet6 = true;  // the resolver may give 127.0.0.1 or ::1
        add_allow(s, "localhost");
        s.reasons.push_back(what + ": localhost");
        return;
    }
    if (const auto ip = parse_ip(device.host)) {
        s.reasons.push_back(what + ": " + allow_ip(s, *ip));
        return;
    }
    const std::vector<std::string> addresses = hosts.lookup(device.host);
    if (addresses.empty()) {
        s.problems.push_back(what + ": the host name '" + device.host +
                             "' is not in /etc/hosts, so the service may not reach it (IPAddressDeny=any). "
                             "r2dlidard-generator runs before the network is up and does not ask DNS: write an IP "
                             "address, add the name to /etc/hosts, or allow its addresses in a drop-in "
                             "/etc/systemd/system/r2dlidard.service.d/60-network.conf (IPAddressAllow=ADDRESS); "
                             "then systemctl daemon-reload");
        return;
    }
    std::string added;
    for (const std::string& a : addresses) {
        if (const auto ip = parse_ip(a)) added += (added.empty() ? "" : " ") + allow_ip(s, *ip);
    }
    s.reasons.push_back(what + ": " + added + " (/etc/hosts)");
}

/// The control TCP listener: its clients' addresses. Loopback: this machine only. Any other
/// address: clients may come from anywhere, which only a drop-in of the administrator can narrow.
void add_listener(NetworkSandbox& s, const std::string& key, const ListenAddress& listen) {
    const std::string what = key + " " + listen.to_string();
    const auto ip = parse_ip(listen.host);
    // "localhost" binds 127.0.0.1 (ControlServer::listen_tcp).
    (ip && ip->v6 ? s.af_inet6 : s.af_inet) = true;
    if (listen.is_loopback()) {
        add_allow(s, "localhost");
        s.reasons.push_back(what + ": clients on this machine (localhost)");
        return;
    }
    add_allow(s, "any");
    s.reasons.push_back(what + ": clients from any address (narrow it with IPAddressAllow= in a drop-in "
                               "/etc/systemd/system/r2dlidard.service.d/60-network.conf)");
}

void finish(NetworkSandbox& s) {
    if (std::find(s.allow.begin(), s.allow.end(), "any") != s.allow.end()) {
        s.allow = {"any"};
    } else if (s.af_inet || s.af_inet6) {
        // Loopback reaches this machine only: r2dsim, a loopback listener's clients.
        if (std::find(s.allow.begin(), s.allow.end(), "localhost") == s.allow.end())
            s.allow.insert(s.allow.begin(), "localhost");
    }
}

}  // namespace

HostsFile HostsFile::parse(std::string_view text) {
    HostsFile hosts;
    std::istringstream in{std::string(text)};
    std::string line;
    while (std::getline(in, line)) {
        if (const auto hash = line.find('#'); hash != std::string::npos) line.erase(hash);
        std::istringstream fields(line);
        std::string address;
        if (!(fields >> address) || !parse_ip(address)) continue;
        for (std::string name; fields >> name;) hosts.entries_.emplace_back(name, address);
    }
    return hosts;
}

std::vector<std::string> HostsFile::lookup(std::string_view name) const {
    std::vector<std::string> out;
    for (const auto& [n, a] : entries_)
        if (iequals(n, name) && std::find(out.begin(), out.end(), a) == out.end()) out.push_back(a);
    return out;
}

std::string NetworkSandbox::families() const {
    std::string f = "AF_UNIX";
    if (af_inet) f += " AF_INET";
    if (af_inet6) f += " AF_INET6";
    if (af_netlink) f += " AF_NETLINK";
    return f;
}

NetworkSandbox network_sandbox(const DaemonConfig& config, const HostsFile& hosts) {
    NetworkSandbox s;
    add_device(s, "lidar.device", config.lidar.device, hosts);
    add_device(s, "ptu.device", config.ptu.device, hosts);
    if (config.control.tcp) add_listener(s, "control.tcp", *config.control.tcp);
    finish(s);
    return s;
}

NetworkSandbox fallback_network_sandbox(std::string_view error) {
    NetworkSandbox s;
    s.af_netlink = true;
    s.problems.push_back(std::string(error) +
                         ": using the unit's defaults (serial devices only, no IP traffic) until the file is "
                         "fixed and systemd reloaded (systemctl daemon-reload)");
    return s;
}

std::string render_network_dropin(const NetworkSandbox& s, std::string_view source) {
    std::ostringstream out;
    out << "# Written by r2dlidard-generator from " << source << " (at boot and at every `systemctl\n"
        << "# daemon-reload`): the socket families and IP addresses r2dlidard.service needs. Do not edit:\n"
        << "# override it with a drop-in /etc/systemd/system/r2dlidard.service.d/60-network.conf (after\n"
        << "# this one), or replace it with one named 50-network.conf there.\n";
    for (const std::string& r : s.reasons) out << "#   " << r << "\n";
    for (const std::string& p : s.problems) out << "# PROBLEM: " << p << "\n";
    out << "[Service]\n"
        << "RestrictAddressFamilies=\n"
        << "RestrictAddressFamilies=" << s.families() << "\n"
        << "IPAddressDeny=any\n"
        << "IPAddressAllow=\n";
    if (!s.allow.empty()) {
        out << "IPAddressAllow=";
        for (std::size_t i = 0; i < s.allow.size(); ++i) out << (i ? " " : "") << s.allow[i];
        out << "\n";
    }
    return out.str();
}

}  // namespace r2d::daemon
