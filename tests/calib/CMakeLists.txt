r2d_add_test(test_calib SOURCES test_rig_model.cpp LIBS r2d_calib)
# Estimator tests sweep the simulator's rig in process (r2d_sim_core: no Asio, no sockets).
r2d_add_test(test_calib_sweep SOURCES test_sweep.cpp LIBS r2d_calib r2d_sim_core)
r2d_add_test(test_calib_bias NUMERIC SOURCES test_bias.cpp LIBS r2d_calib r2d_sim_core)
r2d_add_test(test_calib_correction SOURCES test_correction.cpp LIBS r2d_calib r2d_sim_core)
r2d_add_test(test_calib_metrics SOURCES test_metrics.cpp LIBS r2d_calib)
r2d_add_test(test_calib_sweep_file SOURCES test_sweep_file.cpp LIBS r2d_calib r2d_sim_core)
r2d_add_test(test_calib_planes NUMERIC SOURCES test_planes.cpp LIBS r2d_calib r2d_sim_core)
r2d_add_test(test_calib_alismail NUMERIC SOURCES test_alismail.cpp LIBS r2d_calib r2d_sim_core)
r2d_add_test(test_calib_joint NUMERIC SOURCES test_joint.cpp LIBS r2d_calib r2d_sim_core)
r2d_add_test(test_calib_pipeline NUMERIC SOURCES test_pipeline.cpp LIBS r2d_calib r2d_sim_core)
# r2dcalib, the program, on a sweep file written in process.
r2d_add_test(test_r2dcalib SPAWNS SOURCES test_r2dcalib.cpp LIBS r2d_calib r2d_sim_core nlohmann_json::nlohmann_json)
target_compile_definitions(test_r2dcalib PRIVATE R2DCALIB_PATH="$<TARGET_FILE:r2dcalib>")
add_dependencies(test_r2dcalib r2dcalib)
# The installation's JSON schema (r2d_calib_json), shared by r2dcalib and r2dlidard's state file.
r2d_add_test(test_calib_json SOURCES test_json.cpp LIBS r2d_calib_json)
