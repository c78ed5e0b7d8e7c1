# Headers only: the one error type (result.hpp, on Debian's tl::expected) and the angle units.
# Every layer may use them, codecs included.
add_library(r2d_base INTERFACE)
target_include_directories(r2d_base INTERFACE include)

add_library(r2d_common src/log.cpp)
target_include_directories(r2d_common PUBLIC include)
target_link_libraries(r2d_common PUBLIC r2d_base PRIVATE spdlog::spdlog)

# The standard library alone: codecs may link it (no logging, no Asio).
add_library(r2d_text src/text.cpp)
target_include_directories(r2d_text PUBLIC include)
target_link_libraries(r2d_text PUBLIC r2d_base)

# Bounded parsing of untrusted JSON (files, requests, protocol lines).
add_library(r2d_json_text src/json_text.cpp)
target_link_libraries(r2d_json_text PUBLIC r2d_text nlohmann_json::nlohmann_json)

# The programs' command lines (include/r2d/common/cli.hpp): CLI11 compiled once, here.
add_library(r2d_cli src/cli.cpp)
target_include_directories(r2d_cli PUBLIC include)
target_link_libraries(r2d_cli PRIVATE CLI11::CLI11)
# It runs once per program start: -Og compiles it in two thirds of -O2's time.
target_compile_options(r2d_cli PRIVATE -Og)
