# systemd's side: sd_notify (READY, STATUS, WATCHDOG, STOPPING), socket activation with a bind
# fallback for the control socket.
add_library(r2d_daemon_systemd src/notify.cpp)
target_include_directories(r2d_daemon_systemd PUBLIC include)
target_link_libraries(r2d_daemon_systemd PUBLIC r2d_base PRIVATE r2d_common PkgConfig::SYSTEMD)
