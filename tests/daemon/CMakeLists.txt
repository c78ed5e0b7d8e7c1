# The daemon's parts in process, one executable: the systemd side, atomic files, the state file,
# the configuration and the shipped files read from the source tree, the network sandbox
# r2dlidard-generator derives from it, the capture pipeline and the sweep recorder against the
# simulator's synthesised sweeps, the protocol's objects beside docs/protocol.md (every member
# the document lists), and the online bias controller (pure decisions, plus the real bias stage
# on synthetic sweeps).
r2d_add_test(test_daemon
  SOURCES test_notify.cpp test_atomic_file.cpp test_state_store.cpp test_daemon_config.cpp test_sandbox.cpp
          test_capture.cpp test_protocol_objects.cpp test_online_bias.cpp test_bias_filter.cpp
  LIBS r2d_daemon r2d_calib_json r2d_common r2d_daemon_config r2d_daemon_capture r2d_daemon_protocol
       r2d_daemon_sched r2d_sim_core)
target_compile_definitions(test_daemon PRIVATE R2D_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

# `cmake --install` of the systemd component into a temporary prefix: the files land, with the
# settings the daemon relies on; then systemd-analyze verify (skipped where it is not installed).
include(GNUInstallDirs)
foreach(mode install verify)
  add_test(NAME systemd_${mode}
           COMMAND ${CMAKE_COMMAND} -E env CMAKE=${CMAKE_COMMAND} bash ${CMAKE_CURRENT_SOURCE_DIR}/check_systemd_install.sh ${mode} ${CMAKE_BINARY_DIR}
                   ${CMAKE_CURRENT_BINARY_DIR}/systemd_${mode} ${CMAKE_INSTALL_FULL_BINDIR})
  set_tests_properties(systemd_${mode} PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 60)
endforeach()
# The sandbox's exposure (`systemd-analyze security --offline=yes`, at most 1.2) with the drop-in
# r2dlidard-generator writes for each kind of configuration, and verify on the result.
add_test(NAME systemd_security
         COMMAND ${CMAKE_COMMAND} -E env CMAKE=${CMAKE_COMMAND} bash ${CMAKE_CURRENT_SOURCE_DIR}/check_systemd_install.sh security
                 ${CMAKE_BINARY_DIR} ${CMAKE_CURRENT_BINARY_DIR}/systemd_security ${CMAKE_INSTALL_FULL_BINDIR}
                 $<TARGET_FILE:r2dlidard-generator> ${PROJECT_SOURCE_DIR})
set_tests_properties(systemd_security PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 60)
add_dependencies(r2d_tests r2dlidard-generator)

# The parts that share data across threads (TSan runs these): the worker; the control server
# in-process on a temporary socket with a scripted backend, through the client library; the
# protocol as a table (every class answered with its id, every ERROR of the server and the
# request parser with its request, field, reason and message); the USB hotplug monitor (libusb:
# the watch list, the bookkeeping, the life cycle with and without USB access, whichever the
# machine gives, plus the forced unavailable paths).
r2d_add_test(test_daemon_threads THREADS
  SOURCES test_worker.cpp test_control_server.cpp test_control_protocol.cpp test_hotplug.cpp
  LIBS r2d_daemon r2d_daemon_control r2d_daemon_hotplug r2d_client r2d_asio r2d_common)

# Tests that run r2dsim and r2dlidard as programs: both built first, their paths and the source
# tree (config/sim/rig.toml) compiled in. Without SOURCES, `name` is also the source file's name.
function(r2d_add_daemon_sim_test name)
  cmake_parse_arguments(D "" "" "SOURCES" ${ARGN})
  if(NOT D_SOURCES)
    set(D_SOURCES ${name}.cpp)
  endif()
  r2d_add_test(${name} SPAWNS ${D_UNPARSED_ARGUMENTS} SOURCES ${D_SOURCES}
               LIBS r2d_client r2d_test_support nlohmann_json::nlohmann_json)
  add_dependencies(${name} r2dsim r2dlidard)
  target_compile_definitions(${name} PRIVATE
    R2DSIM_PATH="$<TARGET_FILE:r2dsim>"
    R2DLIDARD_PATH="$<TARGET_FILE:r2dlidard>"
    R2D_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
endfunction()

# r2dlidard, the program: end to end on r2dsim's rig, with a client on the control socket and a
# NOTIFY_SOCKET the test owns; the refusals only the real daemon's backend produces (without
# devices, and on r2dsim's rig) and a fuzz against the real process (alive, answering, no
# connection or fd leaked); faults during capture through r2dsim's control socket (the daemon
# keeps running, reports, recovers, and marks interrupted sweeps incomplete); its command line
# and startup errors.
r2d_add_daemon_sim_test(test_r2dlidard SLOWEST_S 70
  SOURCES test_r2dlidard_e2e.cpp test_r2dlidard_protocol.cpp test_r2dlidard_faults.cpp test_r2dlidard_cli.cpp)

# r2dlidard capturing with r2dsim's PTU in the most different plausible units (TCP echo on and
# paced with a banner; the pty at 2400 baud with power-up text while it connects; TCP terse,
# no banner, jittered latency).
r2d_add_daemon_sim_test(test_r2dlidard_ptu_variants TIMING)

# r2dlidard in-process on scripted devices and a manual clock: modes, calibration, online bias,
# device faults, reload and stop, in milliseconds.
r2d_add_test(test_daemon_inproc SOURCES test_daemon_inproc.cpp LIBS r2d_daemon_app r2d_daemon_state r2d_calib)

# The sweep scheduler against r2dsim's PTU over TCP (its truth file is the ground truth).
if(TARGET r2dsim)
  r2d_add_test(test_daemon_scheduler SPAWNS SOURCES test_scheduler.cpp
               LIBS r2d_daemon_sched r2d_ptu_d48e r2d_transport r2d_test_support r2d_text nlohmann_json::nlohmann_json)
  add_dependencies(test_daemon_scheduler r2dsim)
  target_compile_definitions(test_daemon_scheduler PRIVATE R2DSIM_PATH="$<TARGET_FILE:r2dsim>")
endif()

# r2dctl run as a program against the in-process control server; its files are read back by the
# independent reader of tests/support. Holds the 36 s stalled-client acceptance run.
r2d_add_test(test_r2dctl SPAWNS SLOWEST_S 36 SOURCES test_r2dctl.cpp
             LIBS r2d_daemon_control r2d_daemon r2d_client r2d_asio r2d_common r2d_test_cloud_reader)
target_compile_definitions(test_r2dctl PRIVATE R2DCTL_PATH="$<TARGET_FILE:r2dctl>")
add_dependencies(test_r2dctl r2dctl)

# The soak's CI smoke (bench/soak.cpp): ~2 min of r2dsim + r2dlidard with a fault every few
# seconds, every kind drawn; fails when a fault is not recovered or a loss is unexplained.
# Label "soak": `ctest -LE soak` leaves it out.
if(TARGET soak)
  add_test(NAME soak_smoke COMMAND soak --duration 110s --fault-interval-s 2 --min-gap-s 0.5 --max-fault-ms 2000
           --settle-s 2 --recovery-bound-s 20 --speed-deg-s 60 --warmup-s 8 --bucket 30s --sample-s 2 --seed 13
           --report ${CMAKE_CURRENT_BINARY_DIR}/soak-smoke.md)
  set_tests_properties(soak_smoke PROPERTIES LABELS soak TIMEOUT 170 RESOURCE_GROUPS realtime:2 COST 1000)
  add_dependencies(r2d_tests soak)
endif()
