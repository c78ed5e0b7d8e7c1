# Interoperability with independent clients against the real r2dsim program over a pty and over
# TCP: MRPT's CHokuyoURG, an SCIP 2.0 client (libmrpt-hwdrivers-dev), and the scripted
# conversations of public PTU-D48E clients (ptu_clients/).
find_package(mrpt-hwdrivers REQUIRED)

if(NOT TARGET r2dsim)
  message(STATUS "tests/interop: no r2dsim target yet, test_interop is not built")
  return()
endif()

r2d_add_test(test_interop SPAWNS
  SOURCES
    test_mrpt_interop.cpp
    mrpt_session.cpp
    scip_wire.cpp
    tcp_tap.cpp
    wire_text.cpp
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

# Public PTU-D48E clients' conversations (ptu_clients/*.conv) replayed against r2dsim's PTU over
# TCP and its pty: POSIX sockets and termios only, no MRPT and no project transport code.
r2d_add_test(test_ptu_clients SPAWNS
  SOURCES
    test_ptu_clients.cpp
    ptu_conversation.cpp
    ptu_replay.cpp
    wire_text.cpp
  LIBS
    r2d_test_support
    Threads::Threads)

add_dependencies(test_ptu_clients r2dsim)
target_compile_definitions(test_ptu_clients PRIVATE
  R2DSIM_PATH="$<TARGET_FILE:r2dsim>"
  R2D_RIG_CONFIG="${PROJECT_SOURCE_DIR}/config/sim/rig.toml"
  R2D_PTU_CLIENTS_DIR="${CMAKE_CURRENT_SOURCE_DIR}/ptu_clients")
