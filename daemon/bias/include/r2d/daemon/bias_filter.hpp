// The online α filter of r2dlidard: every accepted sweep's α (with its σ) is fused by a Kalman
// filter on (α, α̇), so that α's uncertainty falls as sweeps accumulate and a slow thermal drift is
// followed without lag; a real change (a knock, a re-mount) is told from noise by its innovations
// and restarts the filter from the new value. Pure logic on the sweeps' own time stamps: no I/O,
// no clock.
//
// The model: α follows an integrated random walk, α̇ a random walk whose density lets the drift
// rate change by about `drift_deg_per_hour` per hour; each sweep measures α with its own σ. A
// measurement whose normalised innovation ν = (z − α̂)/√(P_αα + σ²) lies beyond ±gate is not
// fused but held as a change candidate: the next accepted sweep confirms it (also beyond the gate,
// on the same side, and within the gate of the candidate) or drops it. A two-sided CUSUM on ν
// clipped at the gate (slack k, threshold h) catches smaller lasting shifts that slip inside it.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>

namespace r2d::daemon {

struct BiasFilterOptions {
    /// |ν| beyond this holds a measurement as a change candidate instead of fusing it. Two in a
    /// row by chance: 7·10⁻⁶ per sweep at 3.
    double gate_sigma = 3.0;
    /// The drift rate may change by about this much within an hour (the rate's random walk).
    double drift_deg_per_hour = 0.01;
    /// CUSUM slack and threshold on ν: a lasting shift of 2σ is found in about 6 sweeps, noise
    /// alone once in about 10⁴ sweeps.
    double cusum_slack = 0.5;
    double cusum_threshold = 8.0;
};

/// How a change was detected.
enum class BiasChangeKind : std::uint8_t {
    confirmed,    ///< two sweeps in a row beyond the gate, agreeing with each other
    cusum,        ///< the CUSUM crossed its threshold
    calibration,  ///< a full calibration set α
};
[[nodiscard]] std::string_view to_string(BiasChangeKind k) noexcept;

struct BiasChangeRecord {
    BiasChangeKind kind = BiasChangeKind::calibration;
    std::uint64_t sweep = 0;      ///< the sweep that completed the detection (0: none)
    double from_rad = 0.0;        ///< the filter's α before
    double to_rad = 0.0;          ///< and after
};

/// What the filter did with one measurement.
enum class BiasFilterStep : std::uint8_t {
    initialised,  ///< the first measurement of an uninitialised filter: α = z
    fused,        ///< inside the gate: fused
    held,         ///< beyond the gate: held as a change candidate, not fused
    changed,      ///< a change was detected: the filter restarted from the new value
};
[[nodiscard]] std::string_view to_string(BiasFilterStep s) noexcept;

/// One sweep's α measurement.
struct BiasMeasurement {
    double alpha_rad = 0.0;
    double sigma_rad = 0.0;       ///< > 0
    std::int64_t stamp_ns = 0;    ///< the sweep's time (monotonic; only differences matter)
    std::uint64_t sweep = 0;
};

struct BiasFilterUpdate {
    BiasFilterStep step = BiasFilterStep::fused;
    double predicted_rad = 0.0;        ///< α̂ at the measurement's time, before it
    double innovation_sigma = 0.0;     ///< ν
    double gate_rad = 0.0;             ///< gate·√(P_αα + σ²): the innovation's bound in α
};

/// The filter's state as STATUS, the BIAS event and the state file show it.
struct BiasFilterState {
    bool initialised = false;
    double alpha_rad = 0.0;
    double alpha_sigma_rad = 0.0;
    double rate_rad_per_s = 0.0;
    double rate_sigma_rad_per_s = 0.0;
    std::uint64_t sweeps_fused = 0;    ///< since the last restart
    double innovation_rms = 0.0;       ///< RMS of ν over recent fused sweeps (≈ 1 with honest σ)
    double cusum_up = 0.0;
    double cusum_down = 0.0;
    bool candidate_held = false;
    std::optional<BiasChangeRecord> last_change;
};

/// Not thread-safe: use it from one thread.
class BiasFilter {
public:
    explicit BiasFilter(BiasFilterOptions options = {});

    /// Starts from a known α (a full calibration, the state file): σ > 0, else uninitialised.
    void reset(double alpha_rad, double alpha_sigma_rad, std::optional<BiasChangeRecord> change = std::nullopt);
    /// Resumes a saved filter: α, its σ (> 0), the drift rate, the sweeps fused and the last
    /// change; the rate's σ restarts from its prior and no candidate is held.
    void restore(double alpha_rad, double alpha_sigma_rad, double rate_rad_per_s, std::uint64_t sweeps_fused,
                 std::optional<BiasChangeRecord> last_change);
    /// Fuses, holds or detects. `m.sigma_rad` must be positive and finite (the caller rejects
    /// others); a stamp before the last one is taken as the last one.
    BiasFilterUpdate update(const BiasMeasurement& m);
    void set_options(const BiasFilterOptions& options) { options_ = options; }

    [[nodiscard]] BiasFilterState state() const;
    [[nodiscard]] bool initialised() const noexcept { return initialised_; }
    [[nodiscard]] double alpha_rad() const noexcept { return alpha_; }
    [[nodiscard]] double alpha_sigma_rad() const noexcept;
    [[nodiscard]] const BiasFilterOptions& options() const noexcept { return options_; }

private:
    struct Window {  ///< the measurements since a CUSUM side last stood at 0
        double weight_sum = 0.0;
        double weighted_alpha_sum = 0.0;  ///< Σ z/σ², each z carried to the window's last stamp
        std::int64_t stamp_ns = 0;
        std::uint64_t count = 0;
        void add(const BiasMeasurement& m, double rate_rad_per_s);
    };
    /// The drift rate's 1σ prior, and the rate of its random walk per √hour.
    [[nodiscard]] double drift_rate_prior_rad_per_s() const noexcept;
    void clear_detection();
    void predict_to(std::int64_t stamp_ns);
    void fuse(const BiasMeasurement& m, double nu);
    void restart(double alpha_rad, double variance, std::uint64_t fused, BiasChangeKind kind, std::uint64_t sweep);
    /// Updates both CUSUM sides with ν: +1 or −1 when that side crossed its threshold, else 0.
    int track_cusum(const BiasMeasurement& m, double nu);
    [[nodiscard]] bool confirms_candidate(const BiasMeasurement& m, double nu) const;
    /// The held candidate's α carried along the drift to `stamp_ns`.
    [[nodiscard]] double candidate_at(std::int64_t stamp_ns) const;

    BiasFilterOptions options_;
    bool initialised_ = false;
    double alpha_ = 0.0;
    double rate_ = 0.0;
    double p_aa_ = 0.0, p_ar_ = 0.0, p_rr_ = 0.0;  ///< covariance of (α, α̇)
    std::optional<std::int64_t> stamp_ns_;  ///< the state's time; unset until a measurement gives one
    std::uint64_t fused_ = 0;
    double nu2_mean_ = 1.0;
    double cusum_up_ = 0.0, cusum_down_ = 0.0;
    Window up_window_, down_window_;
    std::optional<BiasMeasurement> candidate_;
    double candidate_nu_ = 0.0;
    std::optional<BiasChangeRecord> last_change_;
};

}  // namespace r2d::daemon
