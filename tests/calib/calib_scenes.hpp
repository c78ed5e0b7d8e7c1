// The calibration tests name the simulator's reference scenes test::...
#pragma once

#include "r2d/sim/reference_scenes.hpp"

namespace r2d::calib::test {
using namespace r2d::sim::reference;
}  // namespace r2d::calib::test
