r2d_add_test(test_calib SOURCES test_rig_model.cpp LIBS r2d_calib)
# Estimator tests sweep the simulator's rig in process (r2d_sim_core: no Asio, no sockets).
r2d_add_test(test_calib_sweep SOURCES test_sweep.cpp LIBS r2d_calib r2d_sim_core)
r2d_add_test(test_calib_correction SOURCES test_correction.cpp LIBS r2d_calib r2d_sim_core)
r2d_add_test(test_calib_metrics SOURCES test_metrics.cpp LIBS r2d_calib)
r2d_add_test(test_calib_planes SOURCES test_planes.cpp LIBS r2d_calib r2d_sim_core)
r2d_add_test(test_calib_bias SOURCES test_bias.cpp LIBS r2d_calib r2d_sim_core)
r2d_add_test(test_calib_sweep_file SOURCES test_sweep_file.cpp LIBS r2d_calib r2d_sim_core)
