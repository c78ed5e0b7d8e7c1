# Calibration while r2dlidard runs: the full calibration (collects the capture's complete sweeps,
# runs the pipeline as a job, cancels, hands an accepted result over; the CALIBRATE events) and
# the online bias after each sweep (the bias stage as a job, the decision, the BIAS event).
add_library(r2d_daemon_calibration src/calibration_controller.cpp src/bias_stage.cpp)
target_include_directories(r2d_daemon_calibration PUBLIC include)
target_link_libraries(r2d_daemon_calibration
  PUBLIC r2d_calib r2d_client r2d_daemon_worker r2d_daemon_state r2d_daemon_bias r2d_asio r2d_base
         nlohmann_json::nlohmann_json
  PRIVATE r2d_daemon_protocol r2d_calib_json r2d_common)
