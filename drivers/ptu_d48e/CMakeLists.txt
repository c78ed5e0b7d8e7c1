# The PTU-D48E driver: transport + PTU codec + the pan-angle and tilt models. Asio, logging.
add_library(r2d_ptu_d48e src/driver.cpp src/pan_model.cpp src/tilt_model.cpp)
target_include_directories(r2d_ptu_d48e PUBLIC include)
target_link_libraries(r2d_ptu_d48e PUBLIC r2d_base r2d_transport r2d_ptu r2d_asio PRIVATE r2d_common r2d_text Eigen3::Eigen)
