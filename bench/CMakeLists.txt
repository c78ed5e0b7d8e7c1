# Benchmarks print figures; they never pass or fail on time.
add_executable(scip_decode_bench scip_decode_bench.cpp)
target_link_libraries(scip_decode_bench PRIVATE r2d_scip)
