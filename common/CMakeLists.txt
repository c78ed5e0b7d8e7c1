add_library(r2d_common src/log.cpp)
target_include_directories(r2d_common PUBLIC include)
target_link_libraries(r2d_common PRIVATE spdlog::spdlog)

# The standard library alone: codecs may link it (no logging, no Asio).
add_library(r2d_text src/text.cpp)
target_include_directories(r2d_text PUBLIC include)

# Bounded parsing of untrusted JSON (files, requests, protocol lines).
add_library(r2d_json_text src/json_text.cpp)
target_link_libraries(r2d_json_text PUBLIC r2d_text nlohmann_json::nlohmann_json)
