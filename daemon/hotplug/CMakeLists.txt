# USB hotplug (libusb): its own target so that only what watches USB links libusb.
add_library(r2d_daemon_hotplug src/hotplug.cpp)
target_include_directories(r2d_daemon_hotplug PUBLIC include)
target_link_libraries(r2d_daemon_hotplug
  PUBLIC r2d_asio
  PRIVATE r2d_common PkgConfig::LIBUSB)
