r2d_add_test(test_common SOURCES test_base.cpp test_cli.cpp test_log.cpp test_text.cpp LIBS r2d_common r2d_json_text r2d_cli)
