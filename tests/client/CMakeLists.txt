# The protocol codec of r2d_client without sockets.
r2d_add_test(test_client_protocol SOURCES test_protocol.cpp LIBS r2d_client)
