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

# The capture pipeline (scans + pan model -> corrected scan, half-sweep and sweep data) and the
# sweep recorder: pure logic apart from the recorder's files, no Asio, so its tests link little.
add_library(r2d_daemon_capture
  src/capture.cpp
  src/sweep_recorder.cpp)
target_include_directories(r2d_daemon_capture PUBLIC include)
target_link_libraries(r2d_daemon_capture
  PUBLIC r2d_calib r2d_utm30lx r2d_ptu_d48e Eigen3::Eigen
  PRIVATE r2d_daemon r2d_common)
