# r2dscan: stream a UTM-30LX through the driver (device, TCP or replay), one line per second.
add_executable(r2dscan r2dscan.cpp)
target_link_libraries(r2dscan PRIVATE r2d_utm30lx r2d_transport r2d_common CLI11::CLI11)
