# The sweep scheduler: drives the pan-tilt unit on the daemon's io_context (continuous or
# step-and-scan, the tilt kept at −α) and reports sweep boundaries.
add_library(r2d_daemon_sched src/sweep_scheduler.cpp)
target_include_directories(r2d_daemon_sched PUBLIC include)
target_link_libraries(r2d_daemon_sched
  PUBLIC r2d_daemon_bias r2d_daemon_devices r2d_ptu_d48e r2d_calib r2d_asio
  PRIVATE r2d_common)
