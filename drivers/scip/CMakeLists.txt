# The SCIP 2.0 codec depends on the standard library alone: no Asio, no logging.
add_library(r2d_scip src/encoding.cpp src/commands.cpp src/reply_encoder.cpp src/decoder.cpp)
target_include_directories(r2d_scip PUBLIC include)
target_link_libraries(r2d_scip PRIVATE r2d_text)
