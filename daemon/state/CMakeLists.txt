# Atomic file replacement and the persisted calibration state (state.json).
add_library(r2d_daemon_state src/atomic_file.cpp src/state_store.cpp)
target_include_directories(r2d_daemon_state PUBLIC include)
target_link_libraries(r2d_daemon_state
  PUBLIC r2d_calib nlohmann_json::nlohmann_json Eigen3::Eigen
  PRIVATE r2d_calib_json r2d_common r2d_json_text)
