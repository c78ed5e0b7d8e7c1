// The third-party and standard headers most test files include, precompiled once and reused by
// every test executable (tests/CMakeLists.txt): Catch2's single header alone is most of the
// parsing of a small test file.
#pragma once
#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>
#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <map>
#include <memory>
#include <optional>
#include <random>
#include <sstream>
#include <string>
#include <string_view>
#include <thread>
#include <vector>
