// The daemon's persisted calibration state: one JSON file in the state directory
// ($STATE_DIRECTORY, /var/lib/r2dlidard) holding the current installation with its covariance,
// when and by which pipeline it was established, the quality metrics, and the bounded history of
// the online α estimates. Written atomically; a missing, unreadable or corrupt file never stops
// the daemon: it starts from the defaults and says why, and a file it cannot use is kept aside.
//
// The file (format "r2dlidard-state", version 1; SI units):
//   {"format": "r2dlidard-state", "version": 1,
//    "saved": {"time": "2026-12-16T12:34:56.123456789Z", "unix_ns": 1797424496123456789},
//    "calibration": {"pipeline": "paper", "time": "…Z", "unix_ns": …,
//                    "installation": {…r2d/calib/json.hpp…},
//                    "covariance": {"params": ["alpha", "tx"], "matrix": [[…], […]]},
//                    "quality": {…passed through…}},
//    "alpha_history": [{"time": "…Z", "unix_ns": …, "alpha_rad": …, "sigma_rad": …,
//                       "accepted": true, "reason": "…"}, …],      (oldest first)
//    "online_alpha": {"time": "…Z", "unix_ns": …, "alpha_rad": …, "sigma_rad": …, "rate_rad_per_s": …,
//                     "sweeps_fused": 12, "last_change": {"kind": "confirmed", "sweep": 40,
//                     "time": "…Z", "unix_ns": …, "from_rad": …, "to_rad": …}}}   (optional)
// "unix_ns" is authoritative; "time" is the same instant in UTC for people reading the file.
#pragma once

#include "r2d/calib/params.hpp"
#include "r2d/calib/rig_model.hpp"
#include "r2d/common/result.hpp"
#include "r2d/daemon/atomic_file.hpp"

#include <Eigen/Core>

#include <nlohmann/json.hpp>

#include <cstddef>
#include <cstdint>
#include <deque>
#include <filesystem>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace r2d::daemon {

inline constexpr std::string_view kStateFormat = "r2dlidard-state";
inline constexpr int kStateVersion = 1;

/// One online α estimate (after a 360° sweep), accepted or not.
struct AlphaRecord {
    std::int64_t unix_ns = 0;
    double alpha_rad = 0.0;  ///< NaN when the sweep gave no estimate (then not accepted); stored as null
    double sigma_rad = 0.0;  ///< 1σ; NaN like alpha_rad
    bool accepted = false;
    std::string reason;      ///< why accepted or rejected, for a human ("no ceiling", …)
    /// The sweep's id, as in its CLOUD headers and SWEEP/BIAS events (ids restart with the
    /// daemon, so `unix_ns` places it); 0 in files written before ids were kept.
    std::uint64_t sweep_id = 0;
};

/// The online α filter (daemon/bias_filter.hpp) as saved, so that a restart resumes it instead of
/// starting over from the calibration's σ.
struct OnlineAlphaState {
    std::int64_t unix_ns = 0;        ///< when this state was reached
    double alpha_rad = 0.0;          ///< the filter's α (the α in use is the installation's)
    double sigma_rad = 0.0;          ///< > 0
    double rate_rad_per_s = 0.0;     ///< the drift rate
    std::uint64_t sweeps_fused = 0;  ///< since the filter's last restart
    /// The last change: kind "confirmed", "cusum" or "calibration" ("" none), the sweep that
    /// completed it, when, and the filter's α before and after.
    std::string last_change_kind;
    std::uint64_t last_change_sweep = 0;
    std::int64_t last_change_unix_ns = 0;
    double last_change_from_rad = 0.0;
    double last_change_to_rad = 0.0;
};

/// Everything the daemon persists about its calibration.
struct CalibrationState {
    calib::RigInstallation installation;        ///< the installation currently applied
    std::vector<calib::Param> covariance_params; ///< rows/columns of `covariance`, in order
    Eigen::MatrixXd covariance;                 ///< SI; |covariance_params| square (0×0: none)
    std::int64_t unix_ns = 0;                   ///< when `installation` was established; 0: never
    std::string pipeline;                       ///< which pipeline established it; "": defaults
    nlohmann::json quality = nlohmann::json::object();  ///< quality-metrics summary, as given
    std::deque<AlphaRecord> alpha_history;      ///< oldest first, bounded by the store's limit
    std::optional<OnlineAlphaState> online_alpha;  ///< absent until the filter has run

    /// True once a calibration has been recorded (the installation is not just the defaults).
    [[nodiscard]] bool calibrated() const noexcept { return unix_ns != 0 || !pipeline.empty(); }
};

/// Replaces the installation, covariance, time and pipeline with a pipeline's result (the α
/// history is kept). `quality` must be a JSON object (anything else is stored as {}).
void record_calibration(CalibrationState& state, const calib::CalibrationResult& result, std::int64_t unix_ns,
                        nlohmann::json quality = nlohmann::json::object());

/// Appends an α estimate and drops the oldest ones beyond `limit` (0: keep none).
void append_alpha(CalibrationState& state, AlphaRecord record, std::size_t limit);

/// "YYYY-MM-DDTHH:MM:SS.nnnnnnnnnZ" (UTC) for a unix time in nanoseconds.
[[nodiscard]] std::string iso8601_utc(std::int64_t unix_ns);
/// Now, as unix nanoseconds (system clock).
[[nodiscard]] std::int64_t unix_now_ns();

/// The state as the file's JSON, or why it cannot be stored faithfully (a non-finite number
/// where one is required, a covariance whose shape does not match its names). Invalid UTF-8 in
/// strings is replaced when dumped; numbers inside `quality` are passed through as they are.
[[nodiscard]] Result<nlohmann::json> state_to_json(const CalibrationState& state, std::int64_t saved_unix_ns);
/// The state from the file's JSON, or what is wrong with it (naming the key). Strict: the
/// format, the version, the types, finiteness and shapes are checked, unknown keys are errors.
/// An α history longer than `history_limit` keeps its newest entries.
[[nodiscard]] Result<CalibrationState> state_from_json(const nlohmann::json& j, std::size_t history_limit);
/// The state from the file's text, as StateStore::load reads it (empty or white space, nesting
/// deeper than the file ever needs, JSON syntax, then state_from_json), or why it is unusable.
/// In memory, so that it is tested and fuzzed without files. Never throws for what the text holds.
[[nodiscard]] Result<CalibrationState> state_from_text(std::string_view text, std::size_t history_limit);

/// Reads and writes the state file. Not thread-safe; one owner (the daemon's calibration side).
class StateStore {
public:
    struct Options {
        std::filesystem::path directory;        ///< the state directory ($STATE_DIRECTORY)
        std::string file_name = "state.json";
        std::size_t alpha_history_limit = 1000;  ///< newest entries kept
        CalibrationState defaults;              ///< what load() returns without a usable file
    };

    /// Where load() found its state.
    enum class Source {
        file,        ///< read from the file
        missing,     ///< no file: the defaults (first start), logged at info
        unreadable,  ///< the file exists but cannot be read (permissions, I/O): the defaults, warned; the file is
                     ///< renamed aside to `<file>.unreadable-<unix s>`, so the next save does not destroy it
        corrupt,     ///< not a valid state file (garbage, truncated, wrong types, wrong version, a directory):
                     ///< the defaults, warned; the file is renamed aside to `<file>.corrupt-<unix s>`
    };

    struct Loaded {
        CalibrationState state;
        Source source = Source::missing;
        std::string message;                 ///< what happened, as logged ("" when read from the file)
        std::optional<std::filesystem::path> moved_aside;  ///< where a corrupt or unreadable file went
    };

    explicit StateStore(Options options);

    [[nodiscard]] const std::filesystem::path& path() const noexcept { return path_; }
    [[nodiscard]] std::size_t alpha_history_limit() const noexcept { return options_.alpha_history_limit; }

    /// Loads the state; never throws for what is (or is not) on disk. Logs through the "state"
    /// logger: info when the file is missing, a warning naming the problem otherwise. Also removes
    /// temporary files an interrupted save left behind.
    [[nodiscard]] Loaded load(std::int64_t now_unix_ns = unix_now_ns()) const;

    /// Writes `state` atomically (the α history trimmed to the limit). Returns the error (naming
    /// the path and the step, or the value that cannot be stored) or std::nullopt.
    [[nodiscard]] std::optional<FileError> save(const CalibrationState& state,
                                                std::int64_t now_unix_ns = unix_now_ns()) const;

    /// append_alpha with this store's limit.
    void append_alpha(CalibrationState& state, AlphaRecord record) const;

private:
    Options options_;
    std::filesystem::path path_;
};

[[nodiscard]] std::string_view to_string(StateStore::Source s) noexcept;

}  // namespace r2d::daemon
