# r2dlidard's device-free foundations: the systemd side, atomic files, the state file.
r2d_add_test(test_daemon_notify SOURCES test_notify.cpp LIBS r2d_daemon)
r2d_add_test(test_daemon_atomic_file SOURCES test_atomic_file.cpp LIBS r2d_daemon)
r2d_add_test(test_daemon_state SOURCES test_state_store.cpp LIBS r2d_daemon r2d_calib_json r2d_common)

# `cmake --install` of the systemd component into a temporary prefix: the files land, with the
# settings the daemon relies on; then systemd-analyze verify (skipped where it is not installed).
include(GNUInstallDirs)
foreach(mode install verify)
  add_test(NAME systemd_${mode}
           COMMAND ${CMAKE_COMMAND} -E env CMAKE=${CMAKE_COMMAND} bash ${CMAKE_CURRENT_SOURCE_DIR}/check_systemd_install.sh ${mode} ${CMAKE_BINARY_DIR}
                   ${CMAKE_CURRENT_BINARY_DIR}/systemd_${mode} ${CMAKE_INSTALL_FULL_BINDIR})
  set_tests_properties(systemd_${mode} PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 60)
endforeach()

# The control server in-process on a temporary socket with a scripted backend, through the
# client library (docs/protocol.md).
r2d_add_test(test_daemon_control_server SOURCES test_control_server.cpp
             LIBS r2d_daemon_control r2d_daemon r2d_client r2d_asio r2d_common)

# r2dctl run as a program against the in-process control server.
r2d_add_test(test_r2dctl SOURCES test_r2dctl.cpp LIBS r2d_daemon_control r2d_daemon r2d_client r2d_asio r2d_common)
target_compile_definitions(test_r2dctl PRIVATE R2DCTL_PATH="$<TARGET_FILE:r2dctl>")
add_dependencies(test_r2dctl r2dctl)
