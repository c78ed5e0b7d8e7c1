r2d_add_test(test_calib SOURCES test_rig_model.cpp LIBS r2d_calib)
