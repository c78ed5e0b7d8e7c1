# The rig's forward model (the kinematic chain of calibration.md §2.2) on the scan geometry of
# drivers/scan (beam angles and firing times read from PP, shared with the driver), sweeps, the
# estimators. Eigen only: no I/O.
add_library(r2d_calib
  src/rig_model.cpp
  src/sweep.cpp
  src/levenberg_marquardt.cpp
  src/params.cpp
  src/correction.cpp
  src/metrics.cpp
  src/sweep_file.cpp
  src/bias.cpp
  src/bias_change.cpp
  src/cloud_tools.cpp
  src/estimator.cpp
  src/planes.cpp
  src/alismail.cpp
  src/joint.cpp
  src/pipeline.cpp)
target_include_directories(r2d_calib PUBLIC include)
target_link_libraries(r2d_calib PUBLIC r2d_base r2d_scan Eigen3::Eigen PRIVATE NLopt::nlopt nanoflann::nanoflann)

# The installation's JSON schema (r2dcalib's results, r2dlidard's state file): apart from
# r2d_calib so that the estimators do not depend on nlohmann.
add_library(r2d_calib_json src/json.cpp)
target_include_directories(r2d_calib_json PUBLIC include)
target_link_libraries(r2d_calib_json PUBLIC r2d_calib nlohmann_json::nlohmann_json)
