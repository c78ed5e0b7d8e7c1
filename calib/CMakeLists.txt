# Geometry of the scan: beam angles, directions and firing times read from PP. The single source
# of this geometry for the simulator, the driver and the calibration.
add_library(r2d_calib src/scan_geometry.cpp)
target_include_directories(r2d_calib PUBLIC include)
target_link_libraries(r2d_calib PUBLIC Eigen3::Eigen)
