# Geometry and timing of a UTM-30LX scan from the values of PP: below the driver and the
# calibration, which both use it. The standard library only.
add_library(r2d_scan src/scan_geometry.cpp)
target_include_directories(r2d_scan PUBLIC include)
target_link_libraries(r2d_scan PUBLIC r2d_base)
