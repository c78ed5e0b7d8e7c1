# Driver and transport tests. Unit tests replay scripted byte logs through the real
# ReplayTransport; transport tests use real ptys and sockets; the e2e tests (test_driver_e2e) run
# the real simulator program (r2dsim) and the r2dscan tool.
set(_driver_test_libs r2d_utm30lx r2d_transport r2d_scip r2d_calib r2d_common r2d_asio)
r2d_add_test(test_driver SOURCES test_clock_model.cpp test_driver_scripted.cpp test_transport.cpp
             LIBS ${_driver_test_libs})
if(TARGET r2dsim AND TARGET r2dscan)
  r2d_add_test(test_driver_e2e SPAWNS TIMING SLOWEST_S 42 SOURCES test_e2e.cpp test_r2dscan_decode.cpp
               LIBS ${_driver_test_libs} r2d_test_support nlohmann_json::nlohmann_json)
  add_dependencies(test_driver_e2e r2dsim r2dscan)
  target_compile_definitions(test_driver_e2e PRIVATE
    R2DSIM_PATH="$<TARGET_FILE:r2dsim>"
    R2DSCAN_PATH="$<TARGET_FILE:r2dscan>"
    R2D_SOURCE_DIR="${CMAKE_CURRENT_SOURCE_DIR}/../..")
endif()
