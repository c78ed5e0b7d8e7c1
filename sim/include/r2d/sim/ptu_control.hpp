// The PTU's control requests on r2dsim's control socket (pure; same reply style as control.hpp):
//
//   ptu lost_reply RATE   fraction 0..1 of responses (echo and reply) never sent
//   ptu late_reply N MS   the next N (1..1000) replies go out MS (1..60000) ms late, in order
//   ptu garbage N         N (1..65536) random non-LF bytes, then CR LF, between replies
//   ptu stall MS          commands arriving in the next MS ms are ignored; output is held
//   ptu unplug MS         the link is gone for MS ms (pty closed / TCP dropped), then back
//   ptu limit_event P|T   a spurious !P or !T
//   ptu clear             lost_reply 0, no late replies pending, stall ended
//   ptu stats             ok {"commands":..,"replies_lost":..,"replies_late":..,"garbage_bytes":..,"stalls":..,
//                         "unplugs":..,"limit_events":..,"clients":..}
#pragma once

#include "r2d/sim/ptu_device.hpp"

#include <cstdint>
#include <string>
#include <string_view>

namespace r2d::sim {

/// True when `line` is a PTU request (its first word is "ptu").
[[nodiscard]] bool is_ptu_request(std::string_view line) noexcept;

/// Executes one `ptu ...` request line at `now_ns`; `clients` is the number of host links open
/// (TCP client, pty). Never throws.
[[nodiscard]] std::string handle_ptu_control_request(std::string_view line, PtuDevice& device, std::int64_t now_ns,
                                                     std::uint64_t clients);

[[nodiscard]] std::string ptu_stats_json(const PtuCounters& c, std::uint64_t clients);

}  // namespace r2d::sim
