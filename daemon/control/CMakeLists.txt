# The control and stream server (docs/protocol.md) on Asio unix/TCP sockets: its own target so
# that the capture side and the tests link only what they use. The protocol types come from
# r2d_client, shared with the clients.
add_library(r2d_daemon_control src/control_server.cpp)
target_include_directories(r2d_daemon_control PUBLIC include)
target_link_libraries(r2d_daemon_control
  PUBLIC r2d_daemon_cloud r2d_client nlohmann_json::nlohmann_json
  PRIVATE r2d_asio r2d_common)
