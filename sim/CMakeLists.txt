# The simulator: the pure device cores, scene and rig (r2d_sim_core: no Asio, no I/O, what
# estimator tests and benchmarks link), their Asio transports and configuration (r2d_sim), and
# the r2dsim program.
add_library(r2d_sim_core
  src/scene.cpp
  src/device.cpp
  src/ptu_device.cpp
  src/rig.cpp)
target_include_directories(r2d_sim_core PUBLIC include)
target_link_libraries(r2d_sim_core PUBLIC r2d_scip r2d_ptu r2d_calib Eigen3::Eigen)

add_library(r2d_sim
  src/config.cpp
  src/control.cpp
  src/server.cpp
  src/control_client.cpp
  src/ptu_control.cpp
  src/ptu_server.cpp
  src/device_link.cpp
  src/rig_truth.cpp
  src/rig_control.cpp)
target_include_directories(r2d_sim PUBLIC include)
target_link_libraries(r2d_sim
  PUBLIC r2d_sim_core r2d_config r2d_asio
  PRIVATE r2d_common nlohmann_json::nlohmann_json)

add_executable(r2dsim r2dsim_main.cpp)
target_link_libraries(r2dsim PRIVATE r2d_sim r2d_common r2d_cli)
