// The online bias of r2dlidard: after each complete sweep in capture mode the bias stage runs as a
// job (never on the event loop); back on the io thread the OnlineBias controller decides whether
// the α in use moves, the decision goes into the α history and out as a BIAS event
// (docs/protocol.md), and a moved α is applied through AppliedCalibration.
#pragma once

#include "r2d/calib/bias.hpp"
#include "r2d/daemon/applied_calibration.hpp"
#include "r2d/daemon/online_bias.hpp"
#include "r2d/daemon/worker.hpp"

#include <boost/asio/io_context.hpp>
#include <nlohmann/json.hpp>

#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <vector>

namespace r2d::daemon {

class BiasStage {
public:
    /// The bias stage on one sweep (calib::find_bias_angle in r2dlidard). Runs as a job.
    using Estimator = std::function<calib::BiasResult(const calib::Sweep&, const calib::BiasOptions&)>;

    struct Callbacks {
        /// Whether a result that comes back still counts (not after a stop, nor while a full
        /// calibration runs: it supersedes the online estimate).
        std::function<bool()> wanted;
        /// A BIAS event.
        std::function<void(const nlohmann::json&)> publish;
        /// The decision moved α (AppliedCalibration has it): apply it to the clouds and the tilt.
        std::function<void()> alpha_changed;
    };

    /// `stage`: the estimator's options ([online_bias] min_pairs, mixed_sweep_t); the range
    /// offset is set per sweep from the installation in use.
    BiasStage(boost::asio::io_context& io, JobQueue& jobs, AppliedCalibration& applied, Estimator estimator,
              OnlineBiasOptions options, calib::BiasOptions stage, Callbacks callbacks);
    ~BiasStage();
    BiasStage(const BiasStage&) = delete;
    BiasStage& operator=(const BiasStage&) = delete;

    /// A reload: new options, the α and σ in use carry on.
    void set_options(const OnlineBiasOptions& options, const calib::BiasOptions& stage);
    /// Estimates α on complete sweep `sweep_id` (taken at the commanded tilts `tilts_rad`: one).
    void estimate(std::shared_ptr<const calib::Sweep> sweep, std::uint64_t sweep_id,
                  const std::vector<double>& tilts_rad);
    /// After a full calibration (solved on sweeps up to `sweep_id`): α and its σ, as it gave
    /// them; the filter restarts there.
    void reset(double alpha_rad, double alpha_sigma_rad, std::uint64_t sweep_id = 0);
    void set_tilt_unit(std::optional<TiltAxisUnit> unit) { online_.set_tilt_unit(unit); }

    [[nodiscard]] const OnlineBias& online() const noexcept { return online_; }
    /// The last decision and its sweep's id.
    [[nodiscard]] const std::optional<BiasDecision>& last() const noexcept { return last_; }
    [[nodiscard]] std::uint64_t last_sweep() const noexcept { return last_sweep_; }

private:
    void decide(const calib::BiasResult& result, double tilt_rad, std::int64_t stamp_ns, std::uint64_t sweep_id);
    /// The state file's filter, when it holds one (at construction).
    void resume_saved_filter();
    /// The filter into the state (saved with the next save).
    void persist_filter();

    boost::asio::io_context& io_;
    JobQueue& jobs_;
    AppliedCalibration& applied_;
    Estimator estimator_;
    OnlineBias online_;
    calib::BiasOptions stage_;
    Callbacks callbacks_;
    std::optional<BiasDecision> last_;
    std::uint64_t last_sweep_ = 0;
    std::int64_t last_change_unix_ns_ = 0;
    /// A result is decided on the io thread only while this object exists.
    std::shared_ptr<int> token_ = std::make_shared<int>(0);
};

}  // namespace r2d::daemon
