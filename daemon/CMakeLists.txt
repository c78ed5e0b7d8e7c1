# r2dlidard's foundations that need no device: the systemd side (sd_notify, socket activation
include(GNUInstallDirs)
# with a bind fallback), atomic file replacement and the persisted calibration state.
add_library(r2d_daemon
  src/notify.cpp
  src/atomic_file.cpp
  src/state_store.cpp
  src/worker.cpp)
target_include_directories(r2d_daemon PUBLIC include)
target_link_libraries(r2d_daemon
  PUBLIC r2d_calib r2d_transport r2d_asio nlohmann_json::nlohmann_json Eigen3::Eigen
  PRIVATE r2d_calib_json r2d_client r2d_common r2d_json_text PkgConfig::SYSTEMD)

# r2dlidard's configuration (docs/config.md): its own small target so that a test or a tool that
# only reads the configuration links neither libsystemd nor the daemon.
# The network sandbox derived from it (sandbox.hpp) lives here too: r2dlidard-generator needs both.
add_library(r2d_daemon_config src/config.cpp src/sandbox.cpp)
target_include_directories(r2d_daemon_config PUBLIC include)
target_link_libraries(r2d_daemon_config
  PUBLIC r2d_config r2d_calib r2d_common nlohmann_json::nlohmann_json Eigen3::Eigen)

# r2dlidard: the daemon (daemon.cpp wires every component; main.cpp is its process shell).
add_library(r2d_daemon_app src/daemon.cpp)
target_include_directories(r2d_daemon_app PUBLIC include)
target_link_libraries(r2d_daemon_app
  PUBLIC r2d_daemon r2d_daemon_config r2d_daemon_control r2d_daemon_capture r2d_daemon_sched r2d_daemon_hotplug
  PRIVATE r2d_calib_json r2d_utm30lx r2d_ptu_d48e r2d_transport r2d_common)
add_executable(r2dlidard src/main.cpp)
target_link_libraries(r2dlidard PRIVATE r2d_daemon_app r2d_common CLI11::CLI11)
install(TARGETS r2dlidard RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR} COMPONENT daemon)

# r2dlidard-generator: the systemd generator writing r2dlidard.service.d/50-network.conf from the
# configuration ExecStart= reads (systemd/r2dlidard.service.in: %E/r2dlidard/r2dlidard.toml, %E
# being /etc for the system manager). systemd searches /usr/local/lib/… and /usr/lib/… alike.
set(R2D_SYSTEMD_GENERATOR_DIR "lib/systemd/system-generators" CACHE STRING "Where the systemd generator is installed")
add_executable(r2dlidard-generator src/generator_main.cpp)
target_link_libraries(r2dlidard-generator PRIVATE r2d_daemon_config)
target_compile_definitions(r2dlidard-generator PRIVATE R2D_GENERATOR_CONFIG="/etc/r2dlidard/r2dlidard.toml")
install(TARGETS r2dlidard-generator RUNTIME DESTINATION ${R2D_SYSTEMD_GENERATOR_DIR} COMPONENT daemon)

# The capture pipeline (scans + pan model -> corrected scan, half-sweep and sweep data) and the
# sweep recorder: pure logic apart from the recorder's files, no Asio, so its tests link little.
add_library(r2d_daemon_capture
  src/capture.cpp
  src/sweep_recorder.cpp)
target_include_directories(r2d_daemon_capture PUBLIC include)
target_link_libraries(r2d_daemon_capture
  PUBLIC r2d_calib r2d_utm30lx r2d_ptu_d48e Eigen3::Eigen
  PRIVATE r2d_daemon r2d_common)

# The control and stream server (docs/protocol.md) on Asio unix/TCP sockets: its own target so
# that the capture side and the tests link only what they use. The protocol types come from
# r2d_client, shared with the clients.
add_library(r2d_daemon_control src/control_server.cpp)
target_include_directories(r2d_daemon_control PUBLIC include)
target_link_libraries(r2d_daemon_control
  PUBLIC r2d_client nlohmann_json::nlohmann_json
  PRIVATE r2d_asio r2d_common)

# The sweep scheduler (drives the PTU through its driver on the daemon's io_context) and the
# online bias controller (pure logic), apart from r2d_daemon: they need the PTU driver and the
# calibration, not libsystemd or the state file.
add_library(r2d_daemon_sched
  src/online_bias.cpp
  src/sweep_scheduler.cpp)
target_include_directories(r2d_daemon_sched PUBLIC include)
target_link_libraries(r2d_daemon_sched
  PUBLIC r2d_ptu_d48e r2d_calib r2d_asio
  PRIVATE r2d_common)

# USB hotplug (libusb): its own target so that only what watches USB links libusb.
add_library(r2d_daemon_hotplug src/hotplug.cpp)
target_include_directories(r2d_daemon_hotplug PUBLIC include)
target_link_libraries(r2d_daemon_hotplug
  PUBLIC r2d_asio
  PRIVATE r2d_common PkgConfig::LIBUSB)
