# The online bias controller: after each complete sweep, the α filter (bias_filter.hpp: fusion,
# change detection), whether the α in use changes (its own σ, a rate limit) and the tilt command
# for it. Pure logic: no I/O, no Asio, no clock.
add_library(r2d_daemon_bias src/online_bias.cpp src/bias_filter.cpp)
target_include_directories(r2d_daemon_bias PUBLIC include)
target_link_libraries(r2d_daemon_bias PUBLIC r2d_calib r2d_base PRIVATE r2d_common)
