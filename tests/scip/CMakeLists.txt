# The codec's tests link the codec alone: no Asio, no logging.
r2d_add_test(test_scip SOURCES test_encoding.cpp test_commands.cpp test_decoder.cpp test_lookalike.cpp LIBS r2d_scip r2d_test_live_heap)
