# The protocol codec of r2d_client without sockets; its files are read back by the independent
# reader of tests/support.
r2d_add_test(test_client_protocol SOURCES test_protocol.cpp LIBS r2d_client r2d_test_cloud_reader r2d_test_live_heap)
