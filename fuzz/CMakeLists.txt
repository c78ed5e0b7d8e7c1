# libFuzzer targets, one per parser of external input (scripts/fuzz.sh builds and runs them).
# The top-level R2D_BUILD_FUZZ option compiles every library with coverage and ASan/UBSan; each
# target adds libFuzzer's main. Seeds: corpus/<target>/ and what fuzz_seeds writes.
function(r2d_add_fuzzer name)
  cmake_parse_arguments(F "" "" "LIBS" ${ARGN})
  add_executable(${name} ${name}.cpp)
  target_link_libraries(${name} PRIVATE ${F_LIBS})
  target_link_options(${name} PRIVATE -fsanitize=fuzzer)
  list(APPEND R2D_FUZZERS ${name})
  set(R2D_FUZZERS ${R2D_FUZZERS} PARENT_SCOPE)
endfunction()

# The fuzz build compiles only what the targets read with: these libraries take the parsers'
# sources out of the project's bigger ones (the estimators, the daemon's worker, r2dsim's servers),
# which the targets do not need and which would double the build.
set(src ${PROJECT_SOURCE_DIR})
add_library(r2d_fuzz_calib STATIC
  ${src}/calib/src/rig_model.cpp ${src}/calib/src/sweep.cpp
  ${src}/calib/src/sweep_file.cpp ${src}/calib/src/params.cpp ${src}/calib/src/json.cpp
  ${src}/calib/src/planes.cpp ${src}/calib/src/cloud_tools.cpp ${src}/calib/src/levenberg_marquardt.cpp)
target_include_directories(r2d_fuzz_calib PUBLIC ${src}/calib/include)
target_link_libraries(r2d_fuzz_calib PUBLIC r2d_scan r2d_base Eigen3::Eigen nlohmann_json::nlohmann_json PRIVATE nanoflann::nanoflann)
add_library(r2d_fuzz_state STATIC ${src}/daemon/state/src/state_store.cpp ${src}/daemon/state/src/atomic_file.cpp)
target_include_directories(r2d_fuzz_state PUBLIC ${src}/daemon/state/include)
target_link_libraries(r2d_fuzz_state PUBLIC r2d_fuzz_calib r2d_client r2d_common r2d_json_text r2d_transport)
add_library(r2d_fuzz_sim_config STATIC ${src}/sim/src/config.cpp ${src}/sim/src/scene.cpp)
target_include_directories(r2d_fuzz_sim_config PUBLIC ${src}/sim/include)
target_link_libraries(r2d_fuzz_sim_config PUBLIC r2d_config r2d_scip r2d_ptu r2d_fuzz_calib)
add_library(r2d_fuzz_daemon_config STATIC ${src}/daemon/config/src/config.cpp)
target_include_directories(r2d_fuzz_daemon_config PUBLIC ${src}/daemon/config/include)
target_link_libraries(r2d_fuzz_daemon_config PUBLIC r2d_config r2d_fuzz_calib r2d_common PRIVATE r2d_text)

r2d_add_fuzzer(fuzz_scip_decoder LIBS r2d_scip)
r2d_add_fuzzer(fuzz_ptu_decoder LIBS r2d_ptu)
r2d_add_fuzzer(fuzz_control_request LIBS r2d_client)
r2d_add_fuzzer(fuzz_cloud_decoder LIBS r2d_client)
r2d_add_fuzzer(fuzz_daemon_config LIBS r2d_fuzz_daemon_config)
r2d_add_fuzzer(fuzz_sim_config LIBS r2d_fuzz_sim_config)
r2d_add_fuzzer(fuzz_state_file LIBS r2d_fuzz_state)
r2d_add_fuzzer(fuzz_sweep_file LIBS r2d_fuzz_calib)
r2d_add_fuzzer(fuzz_bytelog LIBS r2d_transport)
r2d_add_fuzzer(fuzz_installation_json LIBS r2d_fuzz_calib r2d_json_text)

# Writes the binary seeds (sweep file, state file, byte log, CLOUD stream) with the project's
# own writers, so that they follow the formats as they change.
add_executable(fuzz_seeds fuzz_seeds.cpp)
target_link_libraries(fuzz_seeds PRIVATE r2d_fuzz_state r2d_client)

add_custom_target(r2d_fuzzers DEPENDS ${R2D_FUZZERS} fuzz_seeds)
