# Byte transports (serial/pty, TCP, replay of a byte log) and the recorder. Asio, no protocol.
add_library(r2d_transport
  src/transport.cpp
  src/serial.cpp
  src/tcp.cpp
  src/bytelog.cpp
  src/replay.cpp
  src/recorder.cpp)
target_include_directories(r2d_transport PUBLIC include)
# PUBLIC r2d_common: connection.hpp (header-only, a template) logs through the facade.
target_link_libraries(r2d_transport PUBLIC r2d_asio r2d_common)
