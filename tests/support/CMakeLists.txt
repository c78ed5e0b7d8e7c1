# Support code shared by the tests that run the real r2dsim program: the child process (spawn,
# ready line, stdout drain, SIGTERM then SIGKILL), control requests through the simulator's own
# client (r2d::sim::send_control_request) and the scan-truth reader. No MRPT here: test_sim and
# test_driver link it too.
find_package(Threads REQUIRED)

add_library(r2d_test_support STATIC
  child_process.cpp
  sim_process.cpp
  control.cpp
  scan_truth.cpp)
# Included as "support/<name>.hpp".
target_include_directories(r2d_test_support PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/..)
target_link_libraries(r2d_test_support
  PUBLIC nlohmann_json::nlohmann_json Threads::Threads
  PRIVATE r2d_sim r2d_text)

r2d_test_code_flags(r2d_test_support)
target_precompile_headers(r2d_test_support REUSE_FROM r2d_test_pch)

r2d_add_test(test_support SPAWNS SOURCES test_support.cpp LIBS r2d_test_support)

# Live heap bytes of a test binary (replaces its global operator new; under AddressSanitizer asks
# the sanitizer): for tests that bound a decoder's memory. An object library, so the replacement
# is always linked in.
add_library(r2d_test_live_heap OBJECT live_heap.cpp)
target_include_directories(r2d_test_live_heap PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/..)

# The independent PLY / PCD v0.7 reader that judges the files r2dctl record writes. Its own
# library, without r2d_client (it must share nothing with the writer) and without r2d_sim.
add_library(r2d_test_cloud_reader STATIC cloud_file_reader.cpp)
target_include_directories(r2d_test_cloud_reader PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/..)
r2d_add_test(test_cloud_file_reader SOURCES test_cloud_file_reader.cpp LIBS r2d_test_cloud_reader)
