# r2dlidard's configuration (docs/config.md): its own small target so that a test or a tool that
# only reads the configuration links neither libsystemd nor the daemon.
# The network sandbox derived from it (sandbox.hpp) lives here too: r2dlidard-generator needs both.
add_library(r2d_daemon_config src/config.cpp src/sandbox.cpp)
target_include_directories(r2d_daemon_config PUBLIC include)
target_link_libraries(r2d_daemon_config
  PUBLIC r2d_config r2d_calib r2d_common nlohmann_json::nlohmann_json Eigen3::Eigen
  PRIVATE r2d_text)

# r2dlidard-generator: the systemd generator writing r2dlidard.service.d/50-network.conf from the
# configuration ExecStart= reads (systemd/r2dlidard.service.in: %E/r2dlidard/r2dlidard.toml, %E
# being /etc for the system manager). systemd searches /usr/local/lib/… and /usr/lib/… alike.
set(R2D_SYSTEMD_GENERATOR_DIR "lib/systemd/system-generators" CACHE STRING "Where the systemd generator is installed")
add_executable(r2dlidard-generator src/generator_main.cpp)
target_link_libraries(r2dlidard-generator PRIVATE r2d_daemon_config)
set_target_properties(r2dlidard-generator PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/daemon)
target_compile_definitions(r2dlidard-generator PRIVATE R2D_GENERATOR_CONFIG="/etc/r2dlidard/r2dlidard.toml")
install(TARGETS r2dlidard-generator RUNTIME DESTINATION ${R2D_SYSTEMD_GENERATOR_DIR} COMPONENT daemon)
