# The PTU codec's tests link the codec alone: no Asio, no logging.
r2d_add_test(test_ptu SOURCES test_commands.cpp test_decoder.cpp LIBS r2d_ptu)
