add_library(r2d_common src/log.cpp)
target_include_directories(r2d_common PUBLIC include)
target_link_libraries(r2d_common PRIVATE spdlog::spdlog)
