r2d_add_test(test_common SOURCES test_log.cpp LIBS r2d_common)
