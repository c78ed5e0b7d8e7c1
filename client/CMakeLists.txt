# r2d_client: the protocol of r2dlidard (docs/protocol.md) as a small library with no Asio: the
# field table, the CLOUD header and payload codec, line framing, the request types with their
# one validator (the daemon's server runs it too), a blocking POSIX-socket client, and PLY/PCD
# writers for recorded clouds.
add_library(r2d_client
  src/protocol.cpp
  src/requests.cpp
  src/connection.cpp
  src/cloud_files.cpp)
target_include_directories(r2d_client PUBLIC include)
target_link_libraries(r2d_client PUBLIC r2d_base nlohmann_json::nlohmann_json PRIVATE r2d_json_text)
