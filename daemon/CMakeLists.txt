# r2dlidard as parts with one job each, each in its own folder and target with its own include
# path, so that a part can include only the headers of the parts it links. From the bottom up:
#   cloud        r2d_daemon_cloud        the corrected cloud frame shared by capture and control (header only)
#   systemd      r2d_daemon_systemd      sd_notify, socket activation, the control socket's listener
#   state        r2d_daemon_state        atomic file replacement, the persisted calibration state
#   worker       r2d_daemon_worker       the one thread for long jobs (estimators, files), and the job queue interface
#   config       r2d_daemon_config       the configuration (docs/config.md), the network sandbox, r2dlidard-generator
#   devices      r2d_daemon_devices      the LIDAR source and pan-tilt unit interfaces, the drivers behind them, the clock
#   capture      r2d_daemon_capture      scans + pan model -> corrected scan and half-sweep frames, 360° sweeps; the recorder
#   bias         r2d_daemon_bias         the online bias controller: whether a sweep's α estimate moves the α in use
#   sched        r2d_daemon_sched        the sweep scheduler: drives the pan-tilt unit, reports sweep boundaries
#   control      r2d_daemon_control      the control and stream server (docs/protocol.md) on Asio sockets
#   protocol     r2d_daemon_protocol     the protocol's objects (STATUS, DEVICES, replies, every event) from plain inputs
#   calibration  r2d_daemon_calibration  the full calibration: collects sweeps, runs the pipeline on the worker, adopts it
#   hotplug      r2d_daemon_hotplug      USB hotplug (libusb)
#   app          r2d_daemon_app          the wiring (Daemon) and r2dlidard's process shell
include(GNUInstallDirs)
foreach(part cloud systemd state worker config devices bias capture sched control protocol calibration hotplug app)
  add_subdirectory(${part})
endforeach()

# The device-free foundations under their former name (tests and benches link it).
add_library(r2d_daemon INTERFACE)
target_link_libraries(r2d_daemon INTERFACE r2d_daemon_systemd r2d_daemon_state r2d_daemon_worker)
