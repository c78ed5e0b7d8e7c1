# PTU-D48E driver tests: the pan-angle model on synthetic samples and the driver against a scripted
# peer speaking the reference's texts (test_ptu_driver); when the simulator is built, end to end
# against r2dsim's PTU over TCP and its pty, once as it is by default and then across a matrix of
# plausible units (test_ptu_driver_e2e: test_ptu_e2e.cpp, test_ptu_matrix.cpp).
set(_ptu_driver_libs r2d_ptu_d48e r2d_ptu r2d_transport r2d_common r2d_asio)
r2d_add_test(test_ptu_driver SOURCES test_pan_model.cpp test_tilt_model.cpp test_ptu_driver_scripted.cpp LIBS ${_ptu_driver_libs})
if(TARGET r2dsim)
  r2d_add_test(test_ptu_driver_e2e SPAWNS TIMING SLOWEST_S 40 SOURCES test_ptu_e2e.cpp test_ptu_matrix.cpp
               LIBS ${_ptu_driver_libs} r2d_test_support r2d_text nlohmann_json::nlohmann_json)
  add_dependencies(test_ptu_driver_e2e r2dsim)
  target_compile_definitions(test_ptu_driver_e2e PRIVATE R2DSIM_PATH="$<TARGET_FILE:r2dsim>"
                                                      R2D_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
endif()
