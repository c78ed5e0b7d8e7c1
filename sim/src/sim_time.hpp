// The simulated clock's conventions shared by the device simulators.
#pragma once

#include <cstdint>
#include <limits>

namespace r2d::sim {

/// "No event scheduled": later than every simulated instant, so that min() over deadlines works.
inline constexpr std::int64_t kNeverNs = std::numeric_limits<std::int64_t>::max();

}  // namespace r2d::sim
