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

# The USB hotplug monitor (libusb): the watch list, the bookkeeping, the life cycle with and
# without USB access (whichever the machine gives, plus the forced unavailable paths).
r2d_add_test(test_daemon_hotplug SOURCES test_hotplug.cpp LIBS r2d_daemon_hotplug r2d_common)
