# Benchmarks print figures; they never pass or fail on time.
#
# A bench whose figures are accuracy or another process's costs (the daemon's CPU, RSS and
# latency, r2dctl's RSS, the soak's ledger) compiles its own code at -Og, as the tests do: the
# code it measures is the libraries' or the programs', built with the build type's flags. A bench
# that times code in its own process keeps the build type's flags.
function(r2d_bench_own_code_og target)
  target_compile_options(${target} PRIVATE -Og)
endfunction()
add_executable(scip_decode_bench scip_decode_bench.cpp)
target_link_libraries(scip_decode_bench PRIVATE r2d_scip)

# phi(t) of the PTU driver against r2dsim's PTU truth (needs the simulator program).
if(TARGET r2dsim)
  add_executable(ptu_pan_model_bench ptu_pan_model_bench.cpp)
  r2d_bench_own_code_og(ptu_pan_model_bench)
  target_link_libraries(ptu_pan_model_bench PRIVATE r2d_ptu_d48e r2d_transport r2d_text nlohmann_json::nlohmann_json)
  target_compile_definitions(ptu_pan_model_bench PRIVATE R2DSIM_PATH="$<TARGET_FILE:r2dsim>")
  add_dependencies(ptu_pan_model_bench r2dsim)
endif()

# The calibration pipelines against the truth over random installations, and the
# speed of the stages on one sweep. One core, figures only.
add_executable(calib_montecarlo calib_montecarlo.cpp)
r2d_bench_own_code_og(calib_montecarlo)
target_link_libraries(calib_montecarlo PRIVATE r2d_calib r2d_sim_core r2d_cli nlohmann_json::nlohmann_json)
add_executable(calib_speed_bench calib_speed_bench.cpp)
target_link_libraries(calib_speed_bench PRIVATE r2d_calib r2d_sim_core r2d_cli)

# Correction throughput on one core.
add_executable(calib_correction_bench calib_correction_bench.cpp)
target_link_libraries(calib_correction_bench PRIVATE r2d_calib r2d_sim_core)

# The bias stage (calib/bias.hpp) on one in-process 360° sweep: median ms per sweep.
add_executable(calib_bias_bench calib_bias_bench.cpp)
target_link_libraries(calib_bias_bench PRIVATE r2d_calib r2d_sim_core)

# The online α loop (the bias stage and daemon::OnlineBias) over thousands of simulated sweeps
# with knocks and a drift: accuracy, detection, mixed sweeps, CPU per sweep.
add_executable(online_bias_longrun online_bias_longrun.cpp)
target_link_libraries(online_bias_longrun PRIVATE r2d_daemon_bias r2d_calib r2d_sim_core r2d_cli nlohmann_json::nlohmann_json)

# Runtime of the Alismail and joint calibration stages on one synthetic 360° sweep.
add_executable(calib_stage_bench calib_stage_bench.cpp)
target_link_libraries(calib_stage_bench PRIVATE r2d_calib r2d_sim_core)

# The timing offset δt the joint stage recovers from two-speed sweeps, against simulated stamp
# latencies: recovered value, error, σ and the consistency of σ.
add_executable(calib_latency_bench calib_latency_bench.cpp)
r2d_bench_own_code_og(calib_latency_bench)
target_link_libraries(calib_latency_bench PRIVATE r2d_calib r2d_sim_core)

# The daemon's capture pipeline: µs per 1081-ray scan (p50, p99, max).
add_executable(capture_bench capture_bench.cpp)
target_link_libraries(capture_bench PRIVATE r2d_daemon_capture r2d_sim_core)

# The control server's cloud stream to 1, 8 and 32 clients (frames/s, MB/s), and the protocol's
# example client (docs/example_client.cpp), built here so that it keeps compiling.
add_executable(control_stream_bench control_stream_bench.cpp)
target_link_libraries(control_stream_bench PRIVATE r2d_daemon_control r2d_daemon r2d_client r2d_asio r2d_cli)
# Peak RSS of r2dctl record --seconds S at 40 Hz x 1081 points (--r2dctl compares builds).
add_executable(record_rss_bench record_rss_bench.cpp)
r2d_bench_own_code_og(record_rss_bench)
target_link_libraries(record_rss_bench PRIVATE r2d_daemon_control r2d_daemon r2d_client r2d_asio r2d_cli)
target_compile_definitions(record_rss_bench PRIVATE R2DCTL_PATH="$<TARGET_FILE:r2dctl>")
add_dependencies(record_rss_bench r2dctl)
add_executable(example_client ${PROJECT_SOURCE_DIR}/docs/example_client.cpp)
r2d_bench_own_code_og(example_client)
target_link_libraries(example_client PRIVATE r2d_client)

# r2dlidard on r2dsim with one client: scans/s, the daemon's CPU and
# RSS, latency from the daemon's read of a scan's last byte to its frame at the client.
if(TARGET r2dsim AND TARGET r2dlidard)
  add_executable(daemon_bench daemon_bench.cpp)
  r2d_bench_own_code_og(daemon_bench)
  target_link_libraries(daemon_bench PRIVATE r2d_client r2d_cli nlohmann_json::nlohmann_json)
  target_compile_definitions(daemon_bench PRIVATE R2DSIM_PATH="$<TARGET_FILE:r2dsim>"
    R2DLIDARD_PATH="$<TARGET_FILE:r2dlidard>" R2D_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    R2D_BUILD_TYPE="$<IF:$<BOOL:${CMAKE_BUILD_TYPE}>,${CMAKE_BUILD_TYPE},multi-config>")
  add_dependencies(daemon_bench r2dsim r2dlidard)
endif()

# The soak: r2dlidard on r2dsim for hours with faults on a seeded random schedule (report,
# time series); its short CI smoke is registered with the tests (label "soak").
if(TARGET r2dsim AND TARGET r2dlidard)
  add_executable(soak soak.cpp)
  r2d_bench_own_code_og(soak)
  target_link_libraries(soak PRIVATE r2d_client r2d_sim r2d_cli nlohmann_json::nlohmann_json)
  target_compile_definitions(soak PRIVATE R2DSIM_PATH="$<TARGET_FILE:r2dsim>"
    R2DLIDARD_PATH="$<TARGET_FILE:r2dlidard>" R2D_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    R2D_BUILD_TYPE="$<IF:$<BOOL:${CMAKE_BUILD_TYPE}>,${CMAKE_BUILD_TYPE},multi-config>")
  add_dependencies(soak r2dsim r2dlidard)
endif()
