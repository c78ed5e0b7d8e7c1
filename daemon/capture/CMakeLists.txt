# The capture pipeline (scans + pan model -> corrected scan, half-sweep and sweep data) and the
# sweep recorder: pure logic apart from the recorder's files, no Asio, so its tests link little.
add_library(r2d_daemon_capture src/capture.cpp src/sweep_recorder.cpp)
target_include_directories(r2d_daemon_capture PUBLIC include)
target_link_libraries(r2d_daemon_capture
  PUBLIC r2d_daemon_cloud r2d_calib r2d_utm30lx r2d_ptu_d48e Eigen3::Eigen
  PRIVATE r2d_daemon_state r2d_common)
