# The geometric model, sweeps, correction, metrics, the sweep file and the installation's JSON
# schema (r2d_calib_json, shared by r2dcalib and r2dlidard's state file): quick, in process.
# Estimator tests sweep the simulator's rig in process (r2d_sim_core: no Asio, no sockets).
r2d_add_test(test_calib SOURCES test_rig_model.cpp test_sweep.cpp test_correction.cpp test_metrics.cpp
             test_sweep_file.cpp test_json.cpp LIBS r2d_calib r2d_calib_json r2d_sim_core)
# The estimators against the simulator's truth: bias, planes, Alismail, joint and the pipelines.
r2d_add_test(test_calib_numeric NUMERIC SOURCES test_bias.cpp test_bias_change.cpp test_planes.cpp test_alismail.cpp test_joint.cpp
             test_pipeline.cpp LIBS r2d_calib r2d_sim_core)
# r2dcalib, the program, on a sweep file written in process.
r2d_add_test(test_r2dcalib SPAWNS SOURCES test_r2dcalib.cpp LIBS r2d_calib r2d_sim_core nlohmann_json::nlohmann_json)
target_compile_definitions(test_r2dcalib PRIVATE R2DCALIB_PATH="$<TARGET_FILE:r2dcalib>")
add_dependencies(test_r2dcalib r2dcalib)
