// The one JSON schema of a RigInstallation, shared by r2dcalib's result and --initial files and
// r2dlidard's state file. SI units, named as in RigInstallation:
//   {"alpha_rad": …, "gamma_rad": …, "psi_rad": …, "t_m": [x, y, z], "range_offset_m": …,
//    "latency_s": …, "tilt_lever_arm_m": [x, y, z], "tilt_zero_error_rad": …, "tilt_axis": [x, y, z]}
// A separate target (r2d_calib_json) so that r2d_calib itself does not depend on nlohmann.
#pragma once

#include "r2d/calib/metrics.hpp"
#include "r2d/calib/params.hpp"
#include "r2d/calib/rig_model.hpp"
#include "r2d/common/result.hpp"

#include <nlohmann/json.hpp>

#include <optional>
#include <string>

namespace r2d::calib {

/// [x, y, z].
[[nodiscard]] nlohmann::json vec3_json(const Eigen::Vector3d& v);

/// Every field of `rig`. Non-finite values come out as JSON null (nlohmann's rendering of NaN),
/// which installation_from_json rejects: check with is_finite(rig) before persisting.
[[nodiscard]] nlohmann::json installation_json(const RigInstallation& rig);

/// Reads an "installation" object. Absent keys take their values from `defaults`; unknown keys,
/// wrong types, non-finite numbers and a zero tilt axis are errors naming the key.
[[nodiscard]] Result<RigInstallation> installation_from_json(const nlohmann::json& j,
                                                             const RigInstallation& defaults = {});

/// True when every number of `rig` is finite.
[[nodiscard]] bool is_finite(const RigInstallation& rig) noexcept;

/// The quality metrics as r2dcalib's result and r2dlidard's CALIBRATE result report them (mm, %):
/// {"planes": [...], "wall_thickness_mm", "has_ceiling", "ceiling", "ceiling_histogram",
/// "ceiling_density"}.
[[nodiscard]] nlohmann::json metrics_json(const QualityMetrics& q);
/// Every parameter of `r` by name: {"alpha": {"unit": "deg", "value", "sigma", "value_si",
/// "sigma_si", "estimated", "observable"[, "truth", "error"]}, ...}; truth and error with `truth`.
[[nodiscard]] nlohmann::json params_json(const CalibrationResult& r, const RigInstallation* truth = nullptr);
/// {"params": ["alpha", ...], "matrix_si": [[...], ...]}.
[[nodiscard]] nlohmann::json covariance_json(const CalibrationResult& r);

}  // namespace r2d::calib
