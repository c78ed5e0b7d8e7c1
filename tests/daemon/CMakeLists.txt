# r2dlidard's device-free foundations: the systemd side, atomic files, the state file.
r2d_add_test(test_daemon_notify SOURCES test_notify.cpp LIBS r2d_daemon)
r2d_add_test(test_daemon_atomic_file SOURCES test_atomic_file.cpp LIBS r2d_daemon)
r2d_add_test(test_daemon_state SOURCES test_state_store.cpp LIBS r2d_daemon r2d_calib_json r2d_common)
