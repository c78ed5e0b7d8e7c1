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

# The control and stream server (docs/protocol.md) on Asio unix/TCP sockets: its own target so
# that the capture side and the tests link only what they use. The protocol types come from
# r2d_client, shared with the clients.
add_library(r2d_daemon_control src/control_server.cpp)
target_include_directories(r2d_daemon_control PUBLIC include)
target_link_libraries(r2d_daemon_control
  PUBLIC r2d_client nlohmann_json::nlohmann_json
  PRIVATE r2d_asio r2d_common)
