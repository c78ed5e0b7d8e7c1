#include "r2d/daemon/calibration_controller.hpp"

#include "r2d/calib/json.hpp"
#include "r2d/common/log.hpp"
#include "r2d/daemon/protocol_objects.hpp"

#include <boost/asio/post.hpp>

#include <utility>

namespace r2d::daemon {

namespace {
const log::Logger& controller_log() {
    static const log::Logger l("r2dlidard");
    return l;
}
}  // namespace

calib::Sweep join_sweeps(const std::vector<std::shared_ptr<const calib::Sweep>>& sweeps) {
    calib::Sweep joined = *sweeps.front();
    for (std::size_t i = 1; i < sweeps.size(); ++i) {
        calib::Sweep next = *sweeps[i];
        const double shift_s = static_cast<double>(next.epoch_ns - joined.epoch_ns) * 1e-9;
        next.time_s += shift_s;
        for (calib::SweepScan& s : next.scans) s.stamp_s += shift_s;
        next.epoch_ns = joined.epoch_ns;
        joined.append(next);
    }
    return joined;
}

CalibrationController::CalibrationController(boost::asio::io_context& io, JobQueue& jobs, Solver solver,
                                             Options options, Callbacks callbacks)
    : io_(io), jobs_(jobs), solver_(std::move(solver)), options_(std::move(options)), callbacks_(std::move(callbacks)) {}

CalibrationController::~CalibrationController() = default;

Result<int> CalibrationController::start(int sweeps, Mode then, std::string_view why) {
    // A run in progress is never restarted behind its requester's back (docs/protocol.md).
    if (run_) return r2d::fail(std::string(kCalibrationInProgress));
    run_ = std::make_shared<Run>();
    run_->wanted = sweeps > 0 ? sweeps : options_.sweeps;
    run_->then = then == Mode::calibrate ? Mode::capture : then;
    controller_log().info("calibration: collecting " + std::to_string(run_->wanted) + " sweep(s) (" + std::string(why) + ")");
    publish_progress("sweep");
    return run_->wanted;
}

Result<Mode> CalibrationController::cancel(std::string_view why) {
    if (!run_) return r2d::fail("no calibration is in progress");
    const Mode then = run_->then;
    controller_log().info("calibration cancelled: " + std::string(why));
    callbacks_.publish(protocol::calibrate_cancelled_event(why));
    run_.reset();
    return then;
}

void CalibrationController::drop() { run_.reset(); }

double CalibrationController::progress() const noexcept {
    if (!run_ || run_->wanted <= 0) return 0.0;
    const double share = 1.0 / (run_->wanted + 1);
    return run_->solving ? run_->wanted * share : static_cast<double>(run_->sweeps.size()) * share;
}

void CalibrationController::on_sweep(std::shared_ptr<const calib::Sweep> sweep, std::uint64_t sweep_id) {
    if (!collecting()) return;
    run_->sweeps.push_back(std::move(sweep));
    run_->sweep_ids.push_back(sweep_id);
    controller_log().info("calibration: sweep " + std::to_string(sweep_id) + " collected (" +
                  std::to_string(run_->sweeps.size()) + "/" + std::to_string(run_->wanted) + ")");
    publish_progress("sweep");
    if (static_cast<int>(run_->sweeps.size()) >= run_->wanted) solve();
}

void CalibrationController::publish_progress(std::string_view stage) {
    callbacks_.publish(protocol::calibrate_progress(stage, run_->sweep_ids, run_->wanted, progress(),
                                                    options_.pipeline_name));
}

void CalibrationController::solve() {
    run_->solving = true;
    publish_progress("solving");
    auto sweeps = std::move(run_->sweeps);
    run_->sweeps.clear();
    auto job = [this, solver = solver_, pipeline = options_.pipeline, sweeps = std::move(sweeps),
                initial = callbacks_.installation(), run = std::weak_ptr<Run>(run_)] {
        auto outcome = std::make_shared<calib::PipelineOutcome>(solver(pipeline, join_sweeps(sweeps), initial));
        boost::asio::post(io_, [this, outcome, run] {
            if (run.expired()) {
                controller_log().info("calibration: the result of a cancelled run is discarded");
                return;
            }
            finish(*outcome);
        });
    };
    if (!jobs_.submit("calibration", std::move(job))) {
        run_->solving = false;
        end_failed("the worker is busy");
    }
}

void CalibrationController::finish(const calib::PipelineOutcome& outcome) {
    const calib::CalibrationResult& r = outcome.result;
    const nlohmann::json metrics = r.ok ? calib::metrics_json(outcome.metrics) : nlohmann::json::object();
    last_ = protocol::calibration_record(r, metrics);
    if (!r.ok) {
        end_failed(r.failure);
        return;
    }
    callbacks_.adopt(outcome, metrics, run_->sweep_ids);
    callbacks_.publish(protocol::calibrate_result(r, metrics, run_->sweep_ids));
    const Mode then = run_->then;
    run_.reset();
    callbacks_.ended(then, Ending::done);
}

void CalibrationController::end_failed(const std::string& why) {
    controller_log().error("calibration failed: " + why);
    callbacks_.publish(protocol::calibrate_failed(why));
    const Mode then = run_->then;
    run_.reset();
    callbacks_.ended(then, Ending::failed);
}

}  // namespace r2d::daemon
