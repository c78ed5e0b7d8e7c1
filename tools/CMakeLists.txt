# r2dscan: stream a UTM-30LX through the driver (device, TCP or replay), one line per second.
# --decode: any recorded stream of device bytes through the SCIP decoder.
add_executable(r2dscan r2dscan.cpp r2dscan_decode.cpp)
target_link_libraries(r2dscan PRIVATE r2d_utm30lx r2d_transport r2d_scip r2d_common r2d_text r2d_cli)

# r2dcalib: offline calibration of a recorded sweep file (docs/r2dcalib.md).
add_executable(r2dcalib r2dcalib.cpp)
target_link_libraries(r2dcalib PRIVATE r2d_calib r2d_calib_json r2d_json_text r2d_cli)

# r2dctl: the command-line client of r2dlidard (docs/protocol.md).
add_executable(r2dctl r2dctl.cpp)
target_link_libraries(r2dctl PRIVATE r2d_client r2d_json_text r2d_cli)
