// The full calibration of r2dlidard, the one authority for it: a run collects the capture
// pipeline's complete 360° sweeps (their ids are the capture's, as in CLOUD headers and SWEEP
// events), joins them, runs the pipeline on the job queue (never on the event loop), and hands an
// accepted result to the daemon to adopt. It can be cancelled at any point; a result that comes
// back for a cancelled run is discarded. It publishes the CALIBRATE events (docs/protocol.md) and
// says which mode the daemon returns to when the run ends. Used on the io thread only.
#pragma once

#include "r2d/calib/pipeline.hpp"
#include "r2d/client/requests.hpp"
#include "r2d/common/result.hpp"
#include "r2d/daemon/worker.hpp"

#include <nlohmann/json.hpp>

#include <boost/asio/io_context.hpp>

#include <cstddef>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

namespace r2d::daemon {

/// The daemon's operating mode (the protocol's MODE values).
using Mode = client::Mode;

/// The refusal of a second run (docs/protocol.md, CALIBRATE).
inline constexpr std::string_view kCalibrationInProgress =
    "a calibration is already in progress (CALIBRATE cancel stops it)";

/// Joins consecutive sweeps into one (a calibration of several sweeps): every sweep is re-based to
/// the first one's epoch. The pan is unwrapped continuously by the PTU model, so the joined sweep
/// stays monotonic unless the model restarted between them (then check() says so).
[[nodiscard]] calib::Sweep join_sweeps(const std::vector<std::shared_ptr<const calib::Sweep>>& sweeps);

class CalibrationController {
public:
    /// The estimator: `pipeline` on the joined sweep from the installation in use (calib::run_pipeline
    /// in r2dlidard). Runs as a job.
    using Solver = std::function<calib::PipelineOutcome(calib::Pipeline pipeline, const calib::Sweep& sweep,
                                                        const calib::RigInstallation& initial)>;

    /// How a run ended, for the daemon's mode change.
    enum class Ending : std::uint8_t { done, failed };

    struct Callbacks {
        /// The installation in use: where the pipeline starts from (read when solving starts).
        std::function<calib::RigInstallation()> installation;
        /// A CALIBRATE event.
        std::function<void(const nlohmann::json&)> publish;
        /// An accepted result (`metrics`: calib::metrics_json of the outcome) solved on the sweeps
        /// `sweep_ids`, before its event.
        std::function<void(const calib::PipelineOutcome&, const nlohmann::json& metrics,
                           const std::vector<std::uint64_t>& sweep_ids)>
            adopt;
        /// The run finished (done or failed, not cancelled): the daemon goes to `then`.
        std::function<void(Mode then, Ending ending)> ended;
    };

    struct Options {
        int sweeps = 1;                   ///< sweeps per run unless the request says
        calib::Pipeline pipeline = calib::Pipeline::joint;
        std::string pipeline_name = "joint";  ///< as the configuration names it, in the progress events
    };

    /// The solver's jobs go to `jobs`; their results come back through `io`.
    CalibrationController(boost::asio::io_context& io, JobQueue& jobs, Solver solver, Options options,
                          Callbacks callbacks);
    ~CalibrationController();
    CalibrationController(const CalibrationController&) = delete;
    CalibrationController& operator=(const CalibrationController&) = delete;

    /// A reload's new settings (for the next run).
    void set_options(Options options) { options_ = std::move(options); }

    /// Starts collecting `sweeps` (0: Options::sweeps); `then` is where the daemon returns after
    /// it (calibrate counts as capture). Returns the sweeps wanted, or kCalibrationInProgress.
    Result<int> start(int sweeps, Mode then, std::string_view why);
    /// Cancels the run in progress (a CALIBRATE cancelled event with `why`); returns its `then`.
    Result<Mode> cancel(std::string_view why);
    /// Forgets the run without an event (the daemon stops).
    void drop();

    /// A complete sweep of the capture pipeline, id `sweep_id`: collected while a run collects.
    void on_sweep(std::shared_ptr<const calib::Sweep> sweep, std::uint64_t sweep_id);

    [[nodiscard]] bool active() const noexcept { return run_ != nullptr; }
    [[nodiscard]] bool solving() const noexcept { return run_ && run_->solving; }
    [[nodiscard]] bool collecting() const noexcept { return run_ && !run_->solving; }
    [[nodiscard]] std::size_t sweeps_done() const noexcept { return run_ ? run_->sweeps.size() : 0; }
    [[nodiscard]] int sweeps_wanted() const noexcept { return run_ ? run_->wanted : 0; }
    /// Collecting sweep k of n is progress k/(n+1); solving is the last share.
    [[nodiscard]] double progress() const noexcept;
    /// The last finished run's record (protocol::calibration_record), null before the first.
    [[nodiscard]] const nlohmann::json& last() const noexcept { return last_; }

private:
    struct Run {
        int wanted = 0;
        Mode then = Mode::capture;
        bool solving = false;
        std::vector<std::shared_ptr<const calib::Sweep>> sweeps;
        std::vector<std::uint64_t> sweep_ids;
    };

    void publish_progress(std::string_view stage);
    void solve();
    void finish(const calib::PipelineOutcome& outcome);
    void end_failed(const std::string& why);

    boost::asio::io_context& io_;
    JobQueue& jobs_;
    Solver solver_;
    Options options_;
    Callbacks callbacks_;
    /// The run in progress. A job holds only a weak reference: a run cancelled (or replaced)
    /// while its pipeline runs is gone when the result arrives, which is then discarded.
    std::shared_ptr<Run> run_;
    nlohmann::json last_;
};

}  // namespace r2d::daemon
