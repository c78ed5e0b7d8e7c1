// The calibration worker.
#include "r2d/daemon/worker.hpp"

#include <catch2/catch.hpp>

#include <atomic>
#include <chrono>
#include <future>
#include <stdexcept>
#include <thread>
#include <vector>

using namespace r2d::daemon;
using namespace std::chrono_literals;

TEST_CASE("the worker runs jobs in order on its own thread and survives a job that throws") {
    Worker worker(4);
    std::vector<int> order;
    std::promise<void> done;
    const auto caller = std::this_thread::get_id();
    std::atomic<bool> other_thread{false};
    REQUIRE(worker.submit("a", [&] { order.push_back(1); other_thread = std::this_thread::get_id() != caller; }));
    REQUIRE(worker.submit("boom", [] { throw std::runtime_error("bad sweep"); }));
    REQUIRE(worker.submit("b", [&] { order.push_back(2); done.set_value(); }));
    REQUIRE(done.get_future().wait_for(10s) == std::future_status::ready);
    // "done" counts after the job returns: wait for the counters to settle.
    for (int i = 0; i < 1000 && worker.stats().done < 3; ++i) std::this_thread::sleep_for(1ms);
    CHECK(order == std::vector<int>{1, 2});
    CHECK(other_thread);
    const auto s = worker.stats();
    CHECK(s.done == 3);
    CHECK(s.failed == 1);
    CHECK(s.refused == 0);
}

TEST_CASE("a full queue refuses instead of blocking, and stop drops what waits") {
    Worker worker(2);
    std::promise<void> release;
    std::shared_future<void> gate = release.get_future().share();
    std::promise<void> started;
    REQUIRE(worker.submit("long", [&] { started.set_value(); gate.wait(); }));
    REQUIRE(started.get_future().wait_for(10s) == std::future_status::ready);
    std::atomic<int> ran{0};
    CHECK(worker.submit("q1", [&] { ++ran; }));
    CHECK(worker.submit("q2", [&] { ++ran; }));
    CHECK_FALSE(worker.submit("q3", [&] { ++ran; }));  // two waiting already
    auto s = worker.stats();
    CHECK(s.running);
    CHECK(s.running_name == "long");
    CHECK(s.queued == 2);
    CHECK(s.refused == 1);
    auto stopped = std::async(std::launch::async, [&] { return worker.stop(); });
    CHECK(stopped.wait_for(50ms) == std::future_status::timeout);  // waits for the running job
    release.set_value();
    REQUIRE(stopped.wait_for(10s) == std::future_status::ready);
    CHECK(stopped.get() == 2);
    CHECK(ran == 0);
    CHECK_FALSE(worker.submit("late", [] {}));
}
