# r2dlidard's foundations that need no device: the systemd side (sd_notify, socket activation
# with a bind fallback), atomic file replacement and the persisted calibration state.
add_library(r2d_daemon
  src/notify.cpp
  src/atomic_file.cpp
  src/state_store.cpp)
target_include_directories(r2d_daemon PUBLIC include)
target_link_libraries(r2d_daemon
  PUBLIC r2d_calib nlohmann_json::nlohmann_json Eigen3::Eigen
  PRIVATE r2d_calib_json r2d_common PkgConfig::SYSTEMD)

# USB hotplug (libusb): its own target so that only what watches USB links libusb.
add_library(r2d_daemon_hotplug src/hotplug.cpp)
target_include_directories(r2d_daemon_hotplug PUBLIC include)
target_link_libraries(r2d_daemon_hotplug
  PUBLIC r2d_asio
  PRIVATE r2d_common PkgConfig::LIBUSB)
