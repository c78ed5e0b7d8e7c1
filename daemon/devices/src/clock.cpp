#include "r2d/daemon/clock.hpp"

#include "r2d/transport/transport.hpp"

#include <boost/asio/steady_timer.hpp>

namespace r2d::daemon {

namespace {

/// A wait that had already expired when it was replaced or cancelled has its handler queued with
/// success: the generation (shared with the handler, gone with the timer) keeps it from firing.
class SteadyTimer final : public Timer {
public:
    explicit SteadyTimer(boost::asio::io_context& io) : timer_(io) {}
    void start(std::chrono::nanoseconds after, std::function<void()> fire) override {
        const std::uint64_t g = ++*generation_;
        timer_.expires_after(after);
        timer_.async_wait([fire = std::move(fire), g, generation = std::weak_ptr<std::uint64_t>(generation_)](
                              const boost::system::error_code& ec) {
            const auto current = generation.lock();
            if (!ec && current && *current == g) fire();
        });
    }
    void cancel() override {
        ++*generation_;
        timer_.cancel();
    }

private:
    boost::asio::steady_timer timer_;
    std::shared_ptr<std::uint64_t> generation_ = std::make_shared<std::uint64_t>(0);
};

}  // namespace

std::int64_t SteadyClock::now_ns() const { return transport::monotonic_now_ns(); }

std::unique_ptr<Timer> SteadyClock::make_timer() { return std::make_unique<SteadyTimer>(io_); }

}  // namespace r2d::daemon
