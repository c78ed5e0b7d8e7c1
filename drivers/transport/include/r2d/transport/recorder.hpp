// Records everything that passes through a transport into a byte log.
#pragma once

#include "r2d/transport/bytelog.hpp"
#include "r2d/transport/transport.hpp"

#include <memory>

namespace r2d::transport {

/// A Transport decorator: forwards every call to `inner` and appends to the log each completed
/// read (rx), each completed write (tx), each successful open (open, with the inner name) and each
/// close or end of stream (close, with the reason). Timestamps are inner->now_ns() when the
/// operation completed. If the log cannot be written the device keeps working; the failure is
/// logged once and readable through log_error().
class Recorder final : public Transport {
public:
    /// Creates the log file; check log_ok() afterwards (a failure is not fatal to the transport).
    /// `note` is appended to the header description (e.g. the driver options a replay needs).
    Recorder(std::unique_ptr<Transport> inner, const std::string& log_path, const std::string& note = {});
    ~Recorder() override;

    [[nodiscard]] const std::string& name() const noexcept override { return inner_->name(); }
    void async_open(OpenHandler handler) override;
    void async_read_some(std::span<char> buffer, IoHandler handler) override;
    void async_write(std::string bytes, IoHandler handler) override;
    void close() noexcept override;
    [[nodiscard]] bool is_open() const noexcept override { return inner_->is_open(); }
    [[nodiscard]] std::int64_t now_ns() const noexcept override { return inner_->now_ns(); }
    [[nodiscard]] bool reopenable() const noexcept override { return inner_->reopenable(); }

    [[nodiscard]] bool log_ok() const noexcept { return log_error_.empty(); }
    [[nodiscard]] const std::string& log_error() const noexcept { return log_error_; }
    [[nodiscard]] Transport& inner() noexcept { return *inner_; }
    /// Flushes buffered records to the file.
    void flush();

private:
    void append(RecordKind kind, std::string_view bytes);

    std::unique_ptr<Transport> inner_;
    ByteLogWriter writer_;
    std::string log_error_;
    bool segment_open_ = false;  ///< an open record was written and no close yet
};

}  // namespace r2d::transport
