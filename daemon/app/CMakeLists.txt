# r2dlidard: the daemon (daemon.cpp wires every part; main.cpp is its process shell).
add_library(r2d_daemon_app src/daemon.cpp)
target_include_directories(r2d_daemon_app PUBLIC include)
target_link_libraries(r2d_daemon_app
  PUBLIC r2d_daemon_config r2d_daemon_control r2d_daemon_systemd
  PRIVATE r2d_daemon_protocol r2d_daemon_state r2d_daemon_worker r2d_daemon_capture r2d_daemon_sched r2d_daemon_hotplug
          r2d_calib_json r2d_utm30lx r2d_ptu_d48e r2d_transport r2d_common)
add_executable(r2dlidard src/main.cpp)
target_link_libraries(r2dlidard PRIVATE r2d_daemon_app r2d_common CLI11::CLI11)
install(TARGETS r2dlidard RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR} COMPONENT daemon)
