# Test executables by layer and by how they run (the labels below), so a codec test never links
# Asio and a calibration test never opens a socket. Every case is registered with ctest through
# catch_discover_tests.
# Catch2 v2 as packaged by Debian is header-only (no Catch2WithMain): compile its main once.
add_library(r2d_catch_main STATIC catch_main.cpp)
target_link_libraries(r2d_catch_main PUBLIC Catch2::Catch2)

# The test executables' own code (assertions, fakes, scripted sessions, Catch2's runner) is
# compiled at -Og: the code under test is the libraries', built with the build type's flags, and
# the tests' own code needs no more than -Og, which compiles much faster than -O2 and still runs
# quickly. A sanitizer build keeps its own flags.
option(R2D_TEST_CODE_OG "Compile the test executables' own files at -Og" ON)
function(r2d_test_code_flags target)
  if(R2D_TEST_CODE_OG AND NOT R2D_SANITIZE)
    target_compile_options(${target} PRIVATE -Og)
  endif()
endfunction()
r2d_test_code_flags(r2d_catch_main)

# One precompiled header (pch.hpp: Catch2, nlohmann, the standard library) built once and reused by
# every test executable, whose files then skip most of their parsing. Only headers every test can
# find without extra include paths or definitions: GCC refuses a precompiled header whose build
# defined a macro the user does not (and -Werror makes that an error, not a slow build).
add_library(r2d_test_pch STATIC pch.cpp)
target_link_libraries(r2d_test_pch PRIVATE Catch2::Catch2 nlohmann_json::nlohmann_json)
target_precompile_headers(r2d_test_pch PRIVATE pch.hpp)
r2d_test_code_flags(r2d_test_pch)
if(R2D_SANITIZE)
  # Catch2's runner is not code under test, and its single header is the heaviest compile of a
  # sanitized build: built plain, the instrumented test code still reports through it.
  target_compile_options(r2d_catch_main PRIVATE -fno-sanitize=all)
endif()

# Each test says how it runs, as a ctest label, so that scripts/sanitize.sh can take the ones that
# run in one process and can be trusted to a sanitizer build:
#   inproc   one process, one thread of interest (the default)
#   threads  one process whose threads share memory, not only sockets (r2d_add_test(... THREADS)):
#            also run under TSan
#   process  runs project programs (r2dsim, r2dlidard, r2dctl, ...) as children, mostly in real
#            time (r2d_add_test(... SPAWNS), with TIMING when it asserts timing): left to the
#            normal build
#   numeric  the estimators' accuracy suites (r2d_add_test(... NUMERIC)): one process, but many
#            full Monte-Carlo and LM runs, minutes each when instrumented; the estimators' code
#            runs under the sanitizers in the quicker calib tests. Left to the normal build.
# The targets r2d_inproc_tests (inproc and threads) and r2d_thread_tests build one group alone.
option(R2D_UNITY_TESTS "Compile each test executable's files as unity batches" ON)
set(R2D_UNITY_TESTS_BATCH 6 CACHE STRING "Test files per unity batch (0: one batch per executable)")
# Scheduling (scripts/test.sh), with tests/ctest-resources.json: "cpu" has two slots per core, and
# "realtime" R2D_REALTIME_TESTS_PER_CORE slots per core.
#   - a test that computes takes a whole core (cpu:2);
#   - a real-time test that asserts timing (clock model, pan model, complete sweeps at 2400 baud;
#     TIMING) takes half a core and a realtime slot: a core then runs one computing test or up
#     to two timing tests, which mostly sleep, but never a timing test beside a computing one;
#   - the other real-time tests (they wait on r2dsim and r2dlidard children) take a realtime
#     slot only.
# So `ctest -j <(2 + realtime per core) x cores> --resource-spec-file …` overlaps the waiting with
# the computing without starving either: the whole suite keeps the cores about half busy.
# ctest starts the highest COST first; a clean clone has no timings of earlier runs, and an
# explicit COST wins over them anyway. Each label has a default COST, and an executable holding
# cases that run half a minute or more says how long its slowest takes on a quiet 2-core machine
# (r2d_add_test(... SLOWEST_S n)), so that those start beside the soak and not at the end.
# Without a resource file (a plain `ctest -j2`) the groups are ignored.
set(R2D_REALTIME_TESTS_PER_CORE 4 CACHE STRING "Real-time tests run at once per core (ctest resource slots)")
cmake_host_system_information(RESULT _r2d_cores QUERY NUMBER_OF_LOGICAL_CORES)
# One pool of each, not one resource per core: with a "cpu" of two slots per core, timing tests
# holding one slot on each core left no core with the two a computing test needs, and the
# computing tests waited until the end.
math(EXPR _r2d_cpu_slots "2 * ${_r2d_cores}")
math(EXPR _r2d_rt_slots "${R2D_REALTIME_TESTS_PER_CORE} * ${_r2d_cores}")
file(WRITE ${CMAKE_CURRENT_BINARY_DIR}/ctest-resources.json
     "{\"version\": {\"major\": 1, \"minor\": 0}, \"local\": [{\"cpu\": [{\"id\": \"0\", \"slots\": ${_r2d_cpu_slots}}], \"realtime\": [{\"id\": \"0\", \"slots\": ${_r2d_rt_slots}}]}]}\n")
set(_r2d_schedule_inproc RESOURCE_GROUPS cpu:2)
set(_r2d_schedule_threads RESOURCE_GROUPS cpu:2)
set(_r2d_schedule_numeric RESOURCE_GROUPS cpu:2)
set(_r2d_schedule_process RESOURCE_GROUPS realtime:1)
set(_r2d_schedule_timing RESOURCE_GROUPS "cpu:1,realtime:1")
set(_r2d_cost_inproc 1)
set(_r2d_cost_threads 1)
set(_r2d_cost_numeric 20)
set(_r2d_cost_process 10)

add_custom_target(r2d_inproc_tests)
add_custom_target(r2d_thread_tests)
# Everything the whole suite runs: the test executables, which depend on the programs they start,
# and the programs the non-Catch tests run: a quicker build while working on a change than the
# whole tree, which scripts/test.sh builds (the benchmarks no test runs too).
add_custom_target(r2d_tests)
function(r2d_add_test name)
  cmake_parse_arguments(T "SPAWNS;THREADS;NUMERIC;TIMING" "SLOWEST_S" "SOURCES;LIBS" ${ARGN})
  add_executable(${name} ${T_SOURCES})
  add_dependencies(r2d_tests ${name})
  target_link_libraries(${name} PRIVATE ${T_LIBS} r2d_catch_main)
  r2d_test_code_flags(${name})
  target_precompile_headers(${name} REUSE_FROM r2d_test_pch)
  # A test executable's files compile as one unit (R2D_UNITY_TESTS): Catch2's header and the
  # layer's headers are parsed and their inline code generated once per executable, not once per
  # file. Each test file therefore keeps its helpers in a namespace named after the file.
  if(R2D_UNITY_TESTS)
    set_target_properties(${name} PROPERTIES UNITY_BUILD ON UNITY_BUILD_BATCH_SIZE ${R2D_UNITY_TESTS_BATCH})
  endif()
  if(T_SPAWNS)
    set(label process)
  elseif(T_NUMERIC)
    set(label numeric)
  elseif(T_THREADS)
    set(label threads)
    add_dependencies(r2d_inproc_tests ${name})
    add_dependencies(r2d_thread_tests ${name})
  else()
    set(label inproc)
    add_dependencies(r2d_inproc_tests ${name})
  endif()
  set(schedule ${_r2d_schedule_${label}})
  if(T_TIMING)
    set(schedule ${_r2d_schedule_timing})
  endif()
  set(cost ${_r2d_cost_${label}})
  if(T_SLOWEST_S)
    set(cost ${T_SLOWEST_S})
  endif()
  # A case's name must not hold ';': CMake splits the discovered name there, and the truncated
  # filter matches no case. --warn NoTests makes such a run fail instead of passing with nothing run.
  catch_discover_tests(${name} EXTRA_ARGS --warn NoTests PROPERTIES TIMEOUT 300 LABELS ${label} ${schedule} COST ${cost})
endfunction()

add_subdirectory(support)
add_subdirectory(common)
add_subdirectory(config)
add_subdirectory(scip)
add_subdirectory(sim)
add_subdirectory(driver)
add_subdirectory(ptu)
add_subdirectory(ptu_driver)
add_subdirectory(calib)
add_subdirectory(client)
add_subdirectory(daemon)
if(R2D_BUILD_INTEROP)
  add_subdirectory(interop)
endif()
