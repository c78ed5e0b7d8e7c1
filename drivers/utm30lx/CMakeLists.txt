# The UTM-30LX driver: transport + SCIP codec + scan geometry + clock model. Asio, logging; no Eigen.
add_library(r2d_utm30lx src/driver.cpp src/clock_model.cpp)
target_include_directories(r2d_utm30lx PUBLIC include)
target_link_libraries(r2d_utm30lx PUBLIC r2d_transport r2d_scip r2d_scan r2d_asio PRIVATE r2d_common)
