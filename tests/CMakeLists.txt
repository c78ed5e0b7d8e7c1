# One test executable per layer, so a codec test never links Asio and a calibration test never
# opens a socket. Each is registered with ctest through catch_discover_tests.
# Catch2 v2 as packaged by Debian is header-only (no Catch2WithMain): compile its main once.
add_library(r2d_catch_main STATIC catch_main.cpp)
target_link_libraries(r2d_catch_main PUBLIC Catch2::Catch2)

function(r2d_add_test name)
  cmake_parse_arguments(T "" "" "SOURCES;LIBS" ${ARGN})
  add_executable(${name} ${T_SOURCES})
  target_link_libraries(${name} PRIVATE ${T_LIBS} r2d_catch_main)
  catch_discover_tests(${name} PROPERTIES TIMEOUT 300)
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
