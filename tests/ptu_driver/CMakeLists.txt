# PTU-D48E driver tests: the pan-angle model on synthetic samples, the driver against a scripted
# peer speaking the reference's texts, and (when the simulator is built) end to end against
# r2dsim's PTU over TCP and its pty, once as it is by default and then across a matrix of
# plausible units (test_ptu_matrix.cpp).
set(_ptu_driver_sources test_pan_model.cpp test_ptu_driver_scripted.cpp)
set(_ptu_driver_libs r2d_ptu_d48e r2d_ptu r2d_transport r2d_common r2d_asio)
if(TARGET r2dsim)
  list(APPEND _ptu_driver_sources test_ptu_e2e.cpp test_ptu_matrix.cpp)
  list(APPEND _ptu_driver_libs r2d_test_support nlohmann_json::nlohmann_json)
endif()
r2d_add_test(test_ptu_driver SOURCES ${_ptu_driver_sources} LIBS ${_ptu_driver_libs})
if(TARGET r2dsim)
  add_dependencies(test_ptu_driver r2dsim)
  target_compile_definitions(test_ptu_driver PRIVATE R2DSIM_PATH="$<TARGET_FILE:r2dsim>")
endif()
