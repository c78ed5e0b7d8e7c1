# The corrected cloud frame (one scan or one half sweep), produced by capture, streamed by control.
add_library(r2d_daemon_cloud INTERFACE)
target_include_directories(r2d_daemon_cloud INTERFACE include)
