# The TOML reader every configuration uses, without any configuration of its own: the byte
# defence in front of toml++ and the file reader's bounds.
r2d_add_test(test_config SOURCES test_toml_bytes.cpp LIBS r2d_config)
target_compile_definitions(test_config PRIVATE R2D_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
