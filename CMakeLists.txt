cmake_minimum_required(VERSION 3.25)
project(r2dlidar VERSION 0.1.0 LANGUAGES CXX)

# Layers, each one library target (see README "Layout"):
#   r2d_common     logging facade (spdlog)
#   r2d_scip       SCIP 2.0 codec: standard library only
#   r2d_scan       scan geometry and timing from PP: standard library only
#   r2d_transport  byte sources: serial, TCP, replay, recorder (Asio)
#   r2d_utm30lx    UTM-30LX device driver (Asio)
#   r2d_ptu        PTU-D48E ASCII codec: standard library only
#   r2d_ptu_d48e   PTU-D48E device driver and pan-angle model (Asio)
#   r2d_calib      rig model, sweeps and the calibration estimators (Eigen, NLopt, nanoflann)
#   r2d_config     TOML reading with file:line:column errors (toml++)
#   r2d_sim_core   scene, device and rig simulators (no I/O)
#   r2d_sim        r2dsim's servers: pty, TCP, control socket (Asio, toml++)
#   r2d_calib_json the installation's JSON schema (nlohmann), shared by r2dcalib and the daemon
#   r2d_client     the control/stream protocol: field table, CLOUD codec, requests, blocking client
#   r2d_daemon     r2dlidard's systemd side, atomic files, persisted calibration state (libsystemd)
#   r2d_daemon_control  the control server: the protocol on Asio unix/TCP sockets
#   r2d_daemon_config   r2dlidard's configuration (docs/config.md)
#   r2d_daemon_capture  the capture pipeline (scans + pan model -> corrected clouds, sweeps) and the recorder
#   r2d_daemon_sched    the sweep scheduler and the online bias controller
#   r2d_daemon_hotplug  USB hotplug monitor for r2dlidard (libusb-1.0)
#   r2d_daemon_app      r2dlidard itself: every component wired on one io_context

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE RelWithDebInfo CACHE STRING "Build type" FORCE)
endif()

option(R2D_WERROR "Treat warnings as errors (CI turns this on)" OFF)
option(R2D_BUILD_TESTS "Build the test suite" ON)
option(R2D_BUILD_INTEROP "Build the MRPT interoperability tests (needs libmrpt-hwdrivers-dev)" ON)
option(R2D_BUILD_BENCH "Build the benchmarks" ON)
set(R2D_SANITIZE "" CACHE STRING
    "Sanitizers for every target, as -fsanitize= takes them: address,undefined or thread (scripts/sanitize.sh)")
# libFuzzer targets (fuzz/, scripts/fuzz.sh): clang only, in a build directory of their own with
# tests and benchmarks off, since every library is then built with the sanitizers and coverage.
option(R2D_BUILD_FUZZ "Build the libFuzzer targets (clang; instruments every library)" OFF)

add_compile_options(-Wall -Wextra -Wpedantic)
# Debug information is about a third of the compile time: the test command (scripts/test.sh)
# builds without it; a developer's tree keeps it.
option(R2D_DEBUG_INFO "Compile with debug information when the build type asks for it" ON)
if(NOT R2D_DEBUG_INFO)
  add_compile_options(-g0)
endif()
if(R2D_WERROR)
  add_compile_options(-Werror)
endif()
# GCC 12 at -O3 reports impossible std::string copies in inlined libstdc++ code (GCC bug 105329):
# a false positive that would make a Release build with R2D_WERROR fail.
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU" AND CMAKE_CXX_COMPILER_VERSION VERSION_LESS 13)
  add_compile_options(-Wno-restrict)
endif()

# Every target, libraries included: TSan misses races in code it does not instrument, and ASan's
# container checks need both sides of a std::vector built alike. No recovery, so that a UBSan
# report fails its test instead of scrolling past.
if(R2D_SANITIZE)
  string(REPLACE "," ";" _sanitizers "${R2D_SANITIZE}")
  foreach(s IN LISTS _sanitizers)
    if(NOT s MATCHES "^(address|undefined|thread|leak)$")
      message(FATAL_ERROR "R2D_SANITIZE: unknown sanitizer '${s}' (address, undefined, thread, leak)")
    endif()
  endforeach()
  add_compile_options(-fsanitize=${R2D_SANITIZE} -fno-omit-frame-pointer -fno-sanitize-recover=all)
  add_link_options(-fsanitize=${R2D_SANITIZE})
endif()

if(R2D_BUILD_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "R2D_BUILD_FUZZ needs clang (e.g. -DCMAKE_CXX_COMPILER=clang++-16)")
  endif()
  # Coverage for libFuzzer and ASan/UBSan in every library the targets link; a UB report aborts
  # so that the fuzzer keeps the input.
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=undefined
                      -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
endif()

find_package(Threads REQUIRED)
find_package(Boost 1.74 REQUIRED)
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(spdlog 1.10 REQUIRED)
find_package(tomlplusplus 3 REQUIRED)
find_package(nlohmann_json 3.11 REQUIRED)
find_package(CLI11 2 REQUIRED)
find_package(NLopt 2.7 REQUIRED)
find_package(nanoflann 1.4 REQUIRED)
# libsystemd ships no CMake package: sd_notify, sd_watchdog_enabled, sd_listen_fds_with_names.
find_package(PkgConfig REQUIRED)
pkg_check_modules(SYSTEMD REQUIRED IMPORTED_TARGET libsystemd)
# libusb-1.0 for USB hotplug (r2d_daemon_hotplug); pkg-config only, like libsystemd.
pkg_check_modules(LIBUSB REQUIRED IMPORTED_TARGET libusb-1.0)

# Asio as used everywhere in the project: header-only Boost.Asio, no deprecated names.
add_library(r2d_asio INTERFACE)
target_link_libraries(r2d_asio INTERFACE Boost::headers Threads::Threads)
target_compile_definitions(r2d_asio INTERFACE BOOST_ASIO_NO_DEPRECATED)

add_subdirectory(common)
add_subdirectory(drivers)
add_subdirectory(calib)
add_subdirectory(config)
add_subdirectory(sim)
add_subdirectory(client)
add_subdirectory(daemon)
add_subdirectory(tools)
add_subdirectory(systemd)
if(R2D_BUILD_FUZZ)
  add_subdirectory(fuzz)
endif()

if(R2D_BUILD_BENCH)
  add_subdirectory(bench)
endif()

# A library's or program's files compile as unity batches (the test executables set their own,
# tests/CMakeLists.txt): the headers a layer's files share, Eigen's decompositions, nlohmann's
# parser and Asio's reactor, are parsed and their inline code generated once per batch, not once
# per file, which roughly halves such a library's compile. Each file therefore keeps its private
# names distinct from its neighbours'. A single-file target is left alone.
option(R2D_UNITY "Compile each multi-file library and program as unity batches" ON)
set(R2D_UNITY_BATCH 8 CACHE STRING "Files per unity batch of a library or program")
function(r2d_unity_targets dir)
  get_property(targets DIRECTORY ${dir} PROPERTY BUILDSYSTEM_TARGETS)
  foreach(t IN LISTS targets)
    get_target_property(type ${t} TYPE)
    get_target_property(unity ${t} UNITY_BUILD)
    if(NOT type MATCHES "^(STATIC_LIBRARY|OBJECT_LIBRARY|EXECUTABLE)$" OR unity)
      continue()
    endif()
    get_target_property(sources ${t} SOURCES)
    list(FILTER sources INCLUDE REGEX "\\.cpp$")
    list(LENGTH sources n)
    if(n GREATER 1)
      set_target_properties(${t} PROPERTIES UNITY_BUILD ON UNITY_BUILD_BATCH_SIZE ${R2D_UNITY_BATCH})
    endif()
  endforeach()
  get_property(subdirs DIRECTORY ${dir} PROPERTY SUBDIRECTORIES)
  foreach(d IN LISTS subdirs)
    r2d_unity_targets(${d})
  endforeach()
endfunction()
if(R2D_UNITY)
  r2d_unity_targets(${PROJECT_SOURCE_DIR})
endif()

if(R2D_BUILD_TESTS)
  enable_testing()
  find_package(Catch2 2 REQUIRED)
  include(Catch)
  add_subdirectory(tests)
endif()
