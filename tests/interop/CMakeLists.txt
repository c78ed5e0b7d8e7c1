# Interoperability with MRPT's CHokuyoURG, an independent SCIP 2.0 client (libmrpt-hwdrivers-dev),
# against the real r2dsim program over a pty and over TCP.
find_package(mrpt-hwdrivers REQUIRED)

if(NOT TARGET r2dsim)
  message(STATUS "tests/interop: no r2dsim target yet, test_interop is not built")
  return()
endif()

r2d_add_test(test_interop
  SOURCES
    test_mrpt_interop.cpp
    mrpt_session.cpp
    scip_wire.cpp
    tcp_tap.cpp
  LIBS
    r2d_test_support
    mrpt::hwdrivers
    nlohmann_json::nlohmann_json
    Threads::Threads)

add_dependencies(test_interop r2dsim)
# The default room with a black cabinet, so that error codes appear in every scan (see the file).
target_compile_definitions(test_interop PRIVATE
  R2DSIM_PATH="$<TARGET_FILE:r2dsim>"
  R2D_SIM_CONFIG="${CMAKE_CURRENT_SOURCE_DIR}/utm30lx-room-black-cabinet.toml")
