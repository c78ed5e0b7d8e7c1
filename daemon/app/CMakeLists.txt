# r2dlidard: the wiring of the parts (daemon.cpp, status.cpp), the rig they drive (rig.cpp: the
# devices, scheduler, capture, recorder, hotplug), the modes and the requests that steer them
# (modes.cpp; the calibration's pan speeds: calibration_pans.cpp), what the configuration means
# for each part (options.cpp); main.cpp is the process shell.
add_library(r2d_daemon_app src/daemon.cpp src/status.cpp src/options.cpp src/rig.cpp src/modes.cpp
  src/calibration_pans.cpp)
target_include_directories(r2d_daemon_app PUBLIC include)
target_link_libraries(r2d_daemon_app
  PUBLIC r2d_daemon_config r2d_daemon_control r2d_daemon_systemd r2d_daemon_devices r2d_daemon_worker
         r2d_daemon_calibration r2d_base
  PRIVATE r2d_daemon_protocol r2d_daemon_state r2d_daemon_capture r2d_daemon_sched r2d_daemon_bias
          r2d_daemon_hotplug r2d_calib_json r2d_common)
add_executable(r2dlidard src/main.cpp)
target_link_libraries(r2dlidard PRIVATE r2d_daemon_app r2d_common r2d_cli)
# build/daemon/r2dlidard, where the scripts and the README run it.
set_target_properties(r2dlidard PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/daemon)
install(TARGETS r2dlidard RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR} COMPONENT daemon)
