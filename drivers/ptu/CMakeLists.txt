# The PTU-D48E ASCII codec depends on the standard library alone: no Asio, no logging.
add_library(r2d_ptu src/commands.cpp src/decoder.cpp src/reply_format.cpp)
target_include_directories(r2d_ptu PUBLIC include)
