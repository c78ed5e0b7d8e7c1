# The LIDAR source and pan-tilt unit interfaces, the Asio drivers behind them (DriverFactory), and
# the clock (CLOCK_MONOTONIC and steady timers; the in-process tests bring a manual one).
add_library(r2d_daemon_devices src/clock.cpp src/drivers.cpp)
target_include_directories(r2d_daemon_devices PUBLIC include)
target_link_libraries(r2d_daemon_devices
  PUBLIC r2d_daemon_config r2d_utm30lx r2d_ptu_d48e r2d_asio
  PRIVATE r2d_transport)
