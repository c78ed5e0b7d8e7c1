// Replays a recorded byte log as if it were the device.
#pragma once

#include "r2d/transport/bytelog.hpp"
#include "r2d/transport/transport.hpp"

#include <boost/asio/io_context.hpp>
#include <boost/asio/steady_timer.hpp>

#include <cstdint>
#include <optional>

namespace r2d::transport {

/// How fast a replay delivers its bytes.
enum class ReplayPacing : std::uint8_t {
    recorded,  ///< each rx record at its recorded time offset (re-anchored after every write)
    fast,      ///< as fast as the reader takes them
};

/// Counters of a replay.
struct ReplayStats {
    std::uint64_t rx_records = 0;          ///< rx records delivered
    std::uint64_t rx_bytes = 0;
    std::uint64_t writes = 0;              ///< async_write calls
    std::uint64_t write_mismatches = 0;    ///< writes whose bytes differ from the recorded tx record
    std::uint64_t unexpected_writes = 0;   ///< writes where the log had no tx record left in the segment
    std::uint64_t segments_opened = 0;     ///< open records replayed (connections)
};

/// A Transport that reads a byte log (see docs/bytelog.md) and plays the device's side of it.
///
/// Semantics:
/// - The log is a sequence of segments, each starting at an `open` record and ending at a `close`
///   record (or the end of the file). async_open() enters the next segment; it fails with
///   "end of replay" once no segment is left (reopenable() then turns false).
/// - Reads deliver the rx records of the current segment in order (a record larger than the read
///   buffer is delivered over several reads). A `close` record is delivered as end of stream.
/// - Writes are accepted, never sent anywhere. Each write consumes the next tx record and is
///   compared with it; a difference is counted (write_mismatches) and logged at debug.
/// - Causality: rx records that follow a tx record in the log are not delivered before that tx
///   record has been consumed by a write. A driver that repeats the recorded conversation
///   therefore sees every reply after its request, at any pacing.
/// - now_ns() returns the recorded host time of the last record delivered or consumed, so that a
///   driver stamping with it reproduces the recorded host timestamps exactly.
class ReplayTransport final : public Transport {
public:
    ReplayTransport(boost::asio::io_context& io, std::string path,
                    ReplayPacing pacing = ReplayPacing::fast);
    ~ReplayTransport() override;

    [[nodiscard]] const std::string& name() const noexcept override { return name_; }
    void async_open(OpenHandler handler) override;
    void async_read_some(std::span<char> buffer, IoHandler handler) override;
    void async_write(std::string bytes, IoHandler handler) override;
    void close() noexcept override;
    [[nodiscard]] bool is_open() const noexcept override { return open_; }
    [[nodiscard]] std::int64_t now_ns() const noexcept override { return now_ns_; }
    [[nodiscard]] bool reopenable() const noexcept override { return !finished_; }

    [[nodiscard]] const ReplayStats& stats() const noexcept { return stats_; }
    /// True once every record of the log has been replayed (or the log was unreadable).
    [[nodiscard]] bool finished() const noexcept { return finished_; }

private:
    bool load_next();          ///< reads the next record into lookahead_
    void try_deliver();        ///< completes the pending read when allowed
    void consume_tx_before_rx();

    boost::asio::io_context& io_;
    std::string path_;
    std::string name_;
    ReplayPacing pacing_;
    ByteLogReader reader_;
    bool reader_open_ = false;
    std::optional<ByteLogRecord> lookahead_;
    std::size_t lookahead_offset_ = 0;  ///< bytes of an rx lookahead already delivered
    bool open_ = false;
    bool finished_ = false;
    bool segment_ended_ = false;        ///< a close record (or end of file) ended this segment
    std::int64_t now_ns_ = 0;
    // Pacing anchor: recorded time `anchor_rec_ns_` corresponds to steady time `anchor_real_`.
    std::int64_t anchor_rec_ns_ = 0;
    std::int64_t anchor_real_ns_ = 0;
    bool anchored_ = false;
    std::span<char> read_buffer_;
    IoHandler read_handler_;
    boost::asio::steady_timer pace_timer_;
    bool pace_wait_armed_ = false;
    std::uint64_t generation_ = 0;
    ReplayStats stats_;
};

}  // namespace r2d::transport
