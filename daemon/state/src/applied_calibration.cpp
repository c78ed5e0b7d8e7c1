#include "r2d/daemon/applied_calibration.hpp"

#include "r2d/common/log.hpp"
#include "r2d/daemon/online_bias.hpp"

#include <boost/asio/post.hpp>

#include <algorithm>
#include <cmath>
#include <system_error>
#include <utility>

namespace r2d::daemon {

namespace {

const log::Logger& applied_log() {
    static const log::Logger l("r2dlidard");
    return l;
}

StateStore make_store(const StateStore::Options& o) {
    std::error_code ec;
    std::filesystem::create_directories(o.directory, ec);  // systemd's StateDirectory= does it for the service
    if (ec) applied_log().warn("state directory " + o.directory.string() + ": " + ec.message());
    return StateStore(o);
}

}  // namespace

AppliedCalibration::AppliedCalibration(boost::asio::io_context& io, JobQueue& jobs, StateStore::Options options)
    : io_(io), jobs_(jobs), store_(make_store(options)) {
    StateStore::Loaded loaded = store_.load();
    state_ = std::move(loaded.state);
    source_ = std::string(to_string(loaded.source));
    version_ = 1;
    applied_log().info("state " + store_.path().string() + ": " + source_ +
                  (state_.calibrated() ? ", calibrated by " + state_.pipeline + " at " + iso8601_utc(state_.unix_ns)
                                       : ", not calibrated") +
                  ", α " + deg_text(state_.installation.alpha_rad));
}

AppliedCalibration::~AppliedCalibration() = default;

double AppliedCalibration::alpha_sigma_rad() const {
    for (std::size_t i = 0; i < state_.covariance_params.size(); ++i) {
        const auto k = static_cast<Eigen::Index>(i);
        if (state_.covariance_params[i] == calib::Param::alpha && state_.covariance.rows() > k)
            return std::sqrt(std::max(0.0, state_.covariance(k, k)));
    }
    return 0.0;
}

bool AppliedCalibration::range_offset_calibrated() const {
    const auto& p = state_.covariance_params;
    return std::find(p.begin(), p.end(), calib::Param::drho) != p.end();
}

void AppliedCalibration::adopt(const calib::CalibrationResult& result, const nlohmann::json& quality,
                               std::int64_t unix_ns) {
    // Only what the pipeline estimated changes; the tilt axis, lever arm and the rest stay.
    record_calibration(state_, result, unix_ns, quality);
    state_.installation = result.installation;
    ++version_;
}

void AppliedCalibration::set_alpha(double alpha_rad) {
    state_.installation.alpha_rad = alpha_rad;
    ++version_;
}

void AppliedCalibration::append_alpha(AlphaRecord record) { store_.append_alpha(state_, std::move(record)); }

void AppliedCalibration::save_soon() {
    auto job = [this, store = store_, copy = state_, token = std::weak_ptr<int>(token_)] {
        auto error = store.save(copy);
        if (!error) return;
        boost::asio::post(io_, [token, message = error->message] {
            if (!token.expired()) applied_log().error("saving the state: " + message);
        });
    };
    if (!jobs_.submit("save state", std::move(job)))
        applied_log().warn("the worker is busy: the state is saved at the next change or at stop");
}

Result<> AppliedCalibration::save_now() const {
    if (auto error = store_.save(state_)) return fail("saving the state: " + error->message);
    return {};
}

}  // namespace r2d::daemon
