// The calibration r2dlidard applies: the installation in use with its version (the clouds'
// calibration_version), where it came from, and its persistence in the state file. The one owner
// of the installation: a full calibration's result and the online α go through it, and every
// change is saved on the job queue (fsync must not stall the capture path), and once more at stop.
#pragma once

#include "r2d/calib/params.hpp"
#include "r2d/calib/rig_model.hpp"
#include "r2d/common/result.hpp"
#include "r2d/daemon/state_store.hpp"
#include "r2d/daemon/worker.hpp"

#include <boost/asio/io_context.hpp>
#include <nlohmann/json.hpp>

#include <cstdint>
#include <filesystem>
#include <memory>
#include <optional>
#include <string>

namespace r2d::daemon {

class AppliedCalibration {
public:
    /// Loads the state file from `options.directory` (created when missing), as StateStore says:
    /// a missing or corrupt file gives the defaults. Logs what it found.
    AppliedCalibration(boost::asio::io_context& io, JobQueue& jobs, StateStore::Options options);
    ~AppliedCalibration();
    AppliedCalibration(const AppliedCalibration&) = delete;
    AppliedCalibration& operator=(const AppliedCalibration&) = delete;

    [[nodiscard]] const calib::RigInstallation& installation() const noexcept { return state_.installation; }
    /// Grows with every change of the installation (from 1 after loading).
    [[nodiscard]] std::uint64_t version() const noexcept { return version_; }
    [[nodiscard]] const CalibrationState& state() const noexcept { return state_; }
    [[nodiscard]] const std::string& source() const noexcept { return source_; }
    [[nodiscard]] const std::filesystem::path& path() const noexcept { return store_.path(); }
    /// α's σ from the stored covariance (0 without one).
    [[nodiscard]] double alpha_sigma_rad() const;
    /// Whether the applied δρ comes from a calibration that estimated it.
    [[nodiscard]] bool range_offset_calibrated() const;

    /// A full calibration's accepted result: what the pipeline estimated, its covariance and `quality`.
    void adopt(const calib::CalibrationResult& result, const nlohmann::json& quality, std::int64_t unix_ns);
    /// The online bias moved α.
    void set_alpha(double alpha_rad);
    /// One online estimate for the bounded α history (saved with the next save).
    void append_alpha(AlphaRecord record);
    /// The online α filter's state (saved with the next save); nullopt forgets it.
    void set_online_alpha(std::optional<OnlineAlphaState> online) { state_.online_alpha = std::move(online); }

    /// Saves a copy on the job queue; a busy queue saves at the next change or at stop.
    void save_soon();
    /// Saves now (at stop, after the job queue has stopped).
    Result<> save_now() const;

private:
    boost::asio::io_context& io_;
    JobQueue& jobs_;
    StateStore store_;
    CalibrationState state_;
    std::string source_;
    std::uint64_t version_ = 0;
    /// A save's error is logged on the io thread only while this object exists.
    std::shared_ptr<int> token_ = std::make_shared<int>(0);
};

}  // namespace r2d::daemon
