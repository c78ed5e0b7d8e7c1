// The r2dsim control protocol: one text request per line, one reply line per request
// ("ok", "ok <json>" or "error: <text>"). Pure: it acts on a device at a given simulated time.
//
//   corrupt RATE     fraction 0..1 of scan blocks with one data-line checksum altered
//   drop RATE        fraction 0..1 of scan-block bytes dropped
//   garbage N        one burst of N (1..65536) random bytes, never LF, then one LF
//   stall MS         no replies, no scans for MS ms (scans due are counted, not sent)
//   unplug MS        device gone for MS ms, then back as after power-up
//   hwfault CODE MS  stream blocks carry status CODE (21..97) without data for MS ms, then 98
//   freeze MS        the timer stands still for MS ms
//   trouble on|off   II STAT "Trouble!! Error No. =[00->33]", BM 01, scan commands 50
//   corrupt_line KIND RATE  fraction 0..1 of blocks with one checksum of KIND altered:
//                    data (= corrupt), status (any block), timestamp (scan blocks, TM1),
//                    info (VV/PP/II: one KEY:value line)
//   truncate RATE    fraction 0..1 of scan blocks cut inside a data line, the rest unsent
//   missing_empty_line RATE  fraction 0..1 of scan blocks ending "\n" instead of "\n\n"
//   intensity_quirk on|off   ME/GE wider than cluster x 95 deg refused (IntensityQuirk)
//   clear            all faults off
//   stats            counters as JSON
#pragma once

#include "r2d/sim/device.hpp"

#include <cstdint>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

namespace r2d::sim {

/// Server-side figures added to the stats reply.
struct ControlContext {
    std::uint64_t clients = 0;        ///< host connections open now (TCP client, pty present)
    std::uint64_t clients_total = 0;  ///< TCP connections accepted so far
    std::uint64_t clients_refused = 0;///< TCP connections refused (one client at a time, unplugged)
    /// Timer wake-ups 50 ms or more late: the host did not run r2dsim (both devices share its
    /// thread). `late_recent`: the latest 64 as (CLOCK_MONOTONIC ns of the wake-up, ns late).
    std::uint64_t late_wakeups = 0;
    std::int64_t late_max_ns = 0;
    std::vector<std::pair<std::int64_t, std::int64_t>> late_recent;
};

/// Longest control request accepted, in bytes.
inline constexpr std::size_t kMaxControlLineBytes = 1024;

/// Executes one request line (without its LF; a trailing CR is ignored) and returns the reply
/// line without LF. Never throws.
[[nodiscard]] std::string handle_control_request(std::string_view line, Utm30lxDevice& device,
                                                 std::int64_t now_ns, const ControlContext& context);

/// The stats reply's JSON object.
[[nodiscard]] std::string stats_json(const Counters& c, const ControlContext& context);

}  // namespace r2d::sim
