# TOML configuration reading shared by r2dsim and r2dlidard: positions in every error, unknown
# keys rejected, ranges checked. The .toml files beside this are the shipped configurations.
add_library(r2d_config src/toml_reader.cpp src/toml_bytes.cpp)
target_include_directories(r2d_config PUBLIC include)
target_link_libraries(r2d_config PUBLIC r2d_base tomlplusplus::tomlplusplus Eigen3::Eigen)
