# r2dlidard's foundations that need no device: the systemd side (sd_notify, socket activation
# with a bind fallback), atomic file replacement and the persisted calibration state.
add_library(r2d_daemon
  src/notify.cpp
  src/atomic_file.cpp
  src/state_store.cpp)
target_include_directories(r2d_daemon PUBLIC include)
target_link_libraries(r2d_daemon
  PUBLIC r2d_calib nlohmann_json::nlohmann_json Eigen3::Eigen
  PRIVATE r2d_calib_json r2d_common PkgConfig::SYSTEMD)

# The sweep scheduler (drives the PTU through its driver on the daemon's io_context) and the
# online bias controller (pure logic), apart from r2d_daemon: they need the PTU driver and the
# calibration, not libsystemd or the state file.
add_library(r2d_daemon_sched
  src/online_bias.cpp
  src/sweep_scheduler.cpp)
target_include_directories(r2d_daemon_sched PUBLIC include)
target_link_libraries(r2d_daemon_sched
  PUBLIC r2d_ptu_d48e r2d_calib r2d_asio
  PRIVATE r2d_common)
