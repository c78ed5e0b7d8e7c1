# The simulator, its scene and the scan geometry (drivers/scan), in process. Its servers run on
# an io thread and its clients on the test's, but they share only sockets (r2dsim itself has one thread): not a TSan case.
r2d_add_test(test_sim
  SOURCES
    test_scan_geometry.cpp
    test_scene.cpp
    test_device.cpp
    test_faults.cpp
    test_line_faults.cpp
    test_config.cpp
    test_control.cpp
    test_servers.cpp
    test_ptu_device.cpp
  LIBS r2d_sim r2d_ptu r2d_calib r2d_scip r2d_common r2d_asio r2d_test_support nlohmann_json::nlohmann_json)
target_compile_definitions(test_sim PRIVATE R2D_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

# The r2dsim program itself: its command line, the UTM-30LX, the PTU and the rig over its ports.
r2d_add_test(test_sim_r2dsim SPAWNS
  SOURCES
    test_r2dsim.cpp
    test_ptu_r2dsim.cpp
    test_rig_r2dsim.cpp
  LIBS r2d_sim r2d_ptu r2d_calib r2d_scip r2d_common r2d_asio r2d_test_support nlohmann_json::nlohmann_json)
add_dependencies(test_sim_r2dsim r2dsim)
target_compile_definitions(test_sim_r2dsim PRIVATE
  R2DSIM_PATH="$<TARGET_FILE:r2dsim>"
  R2D_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

# The running rig's installation changed through the control socket (rig set / rig show).
r2d_add_test(test_sim_rig_control SPAWNS
  SOURCES test_rig_control.cpp
  LIBS r2d_sim r2d_calib r2d_common r2d_asio r2d_test_support nlohmann_json::nlohmann_json)
add_dependencies(test_sim_rig_control r2dsim)
target_compile_definitions(test_sim_rig_control PRIVATE
  R2DSIM_PATH="$<TARGET_FILE:r2dsim>"
  R2D_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
