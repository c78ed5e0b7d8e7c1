# Atomic file replacement, the persisted calibration state (state.json), and the calibration the
# daemon applies (the installation in use, its version, saved on the job queue).
add_library(r2d_daemon_state src/atomic_file.cpp src/state_store.cpp src/applied_calibration.cpp)
target_include_directories(r2d_daemon_state PUBLIC include)
target_link_libraries(r2d_daemon_state
  PUBLIC r2d_calib r2d_daemon_worker r2d_asio r2d_base nlohmann_json::nlohmann_json Eigen3::Eigen
  PRIVATE r2d_daemon_bias r2d_calib_json r2d_common r2d_json_text)
