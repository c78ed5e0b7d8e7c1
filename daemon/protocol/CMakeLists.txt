# The protocol's objects (docs/protocol.md) built from plain values: DEVICES entries, STATUS's
# daemon members, the answers, every event. No I/O: the control server sends what these build.
add_library(r2d_daemon_protocol src/protocol_objects.cpp)
target_include_directories(r2d_daemon_protocol PUBLIC include)
target_link_libraries(r2d_daemon_protocol
  PUBLIC r2d_daemon_capture r2d_daemon_bias r2d_daemon_worker r2d_utm30lx r2d_ptu_d48e r2d_calib
         nlohmann_json::nlohmann_json
  PRIVATE r2d_daemon_state r2d_calib_json r2d_base)
