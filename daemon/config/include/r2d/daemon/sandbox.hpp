// The network part of r2dlidard's systemd sandbox, derived from its configuration: which socket
// address families the service may create and which IP addresses it may exchange packets with.
// r2dlidard-generator (daemon/src/generator_main.cpp) writes the result as the drop-in
// r2dlidard.service.d/50-network.conf (RestrictAddressFamilies=, IPAddressAllow=) at boot and at
// every `systemctl daemon-reload`; the unit itself carries the strict defaults (IPAddressDeny=any).
//
// Pure: the caller reads the configuration and /etc/hosts. Host names are looked up in /etc/hosts
// only, never through NSS or DNS: a generator runs before the network is up and must not delay
// the boot, and an allow list fixed at boot must not follow DNS answers that change later. A name
// that is not there is refused with the reason (`problems`), and left out of the allow list.
#pragma once

#include "r2d/daemon/config.hpp"

#include <string>
#include <string_view>
#include <utility>
#include <vector>

namespace r2d::daemon {

/// /etc/hosts(5): the addresses given for each name.
class HostsFile {
public:
    /// Lines "ADDRESS NAME [ALIAS…]", '#' to the end of a line a comment; lines whose first
    /// field is not an IPv4 or IPv6 address are skipped (as the C library skips them).
    [[nodiscard]] static HostsFile parse(std::string_view text);
    /// Every address of `name` (ASCII case-insensitive), in file order, without repeats.
    [[nodiscard]] std::vector<std::string> lookup(std::string_view name) const;

private:
    std::vector<std::pair<std::string, std::string>> entries_;  // (name, address)
};

/// What the service needs from the network. AF_UNIX is always needed (the control socket, sd_notify).
struct NetworkSandbox {
    bool af_inet = false;     ///< an IPv4 endpoint, "localhost" or a host name with an IPv4 address
    bool af_inet6 = false;    ///< an IPv6 endpoint, "localhost" or a host name with an IPv6 address
    bool af_netlink = false;  ///< a serial device: USB hotplug reads the kernel's uevents (libusb, udev)
    /// IPAddressAllow= entries in order ("localhost", "192.0.2.10", "any"); empty: no IP traffic.
    std::vector<std::string> allow;
    std::vector<std::string> reasons;   ///< one line per configured endpoint: what it adds
    std::vector<std::string> problems;  ///< what could not be allowed, and what to do about it

    /// "AF_UNIX AF_INET …": the RestrictAddressFamilies= value.
    [[nodiscard]] std::string families() const;
};

/// The sandbox for `config`: each TCP device's address (a host name through `hosts`), the control
/// TCP listener's clients (loopback: localhost; any other address: anyone), localhost whenever an
/// IP family is allowed, AF_NETLINK when a device is serial.
[[nodiscard]] NetworkSandbox network_sandbox(const DaemonConfig& config, const HostsFile& hosts);

/// The sandbox for a configuration that cannot be read (`error`): the unit's own defaults, what
/// the shipped serial-only configuration needs (AF_UNIX AF_NETLINK, no IP traffic). The daemon
/// refuses such a file anyway; this keeps it strict until the file is fixed and systemd reloaded.
[[nodiscard]] NetworkSandbox fallback_network_sandbox(std::string_view error);

/// The drop-in text (a [Service] section resetting and setting RestrictAddressFamilies= and
/// IPAddressAllow=, with IPAddressDeny=any), commented with `source` (the configuration's path),
/// the reasons and the problems.
[[nodiscard]] std::string render_network_dropin(const NetworkSandbox& sandbox, std::string_view source);

}  // namespace r2d::daemon
