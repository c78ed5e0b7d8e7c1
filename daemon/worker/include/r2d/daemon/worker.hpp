// The daemon's calibration worker: one thread that runs what must never run on the event loop
// (the online bias stage on each 360° sweep, the full calibration, writing sweep files, saving
// the state), so that the capture path never waits for an optimiser or a disk. Jobs are queued
// in order; the queue is bounded and a job that does not fit is refused, never blocking the
// caller. Results go back to the event loop by whatever the job captures (asio::post).
#pragma once

#include <condition_variable>
#include <cstddef>
#include <cstdint>
#include <deque>
#include <functional>
#include <mutex>
#include <string>
#include <thread>
#include <utility>

namespace r2d::daemon {

/// What runs the daemon's long jobs: the worker thread in r2dlidard, an inline queue in tests.
/// Results go back to the event loop by whatever the job captures (asio::post).
class JobQueue {
public:
    struct Stats {
        std::size_t queued = 0;        ///< waiting now
        bool running = false;          ///< a job is running now
        std::string running_name;      ///< its name
        std::uint64_t done = 0;        ///< jobs finished (including ones that threw)
        std::uint64_t failed = 0;      ///< jobs that threw
        std::uint64_t refused = 0;     ///< submits refused (queue full or stopping)
    };

    virtual ~JobQueue() = default;
    /// Queues `job` under `name` (for status and logs). False when the job is refused (the queue
    /// is full or stopping): never blocks.
    virtual bool submit(std::string name, std::function<void()> job) = 0;
    /// Stops taking jobs, drops the queued ones (returning how many), waits for the running one.
    virtual std::size_t stop() = 0;
    [[nodiscard]] virtual Stats stats() const = 0;
};

/// Jobs run on the caller's thread when it says so (run_all), in order: deterministic tests of
/// the parts that submit work, including a result that arrives after its run was cancelled.
class ManualJobs final : public JobQueue {
public:
    bool submit(std::string name, std::function<void()> job) override;
    std::size_t stop() override;
    [[nodiscard]] Stats stats() const override;
    /// Runs the queued jobs (and any they queue) now; returns how many ran.
    std::size_t run_all();
    /// Refuse every submit from now on (a busy worker).
    void refuse(bool refuse) noexcept { refusing_ = refuse; }

private:
    std::deque<std::pair<std::string, std::function<void()>>> queue_;
    bool refusing_ = false;
    bool stopped_ = false;
    std::uint64_t done_ = 0, refused_ = 0;
};

class Worker final : public JobQueue {
public:
    /// `max_queued`: jobs waiting (not counting the running one) beyond which submit() refuses.
    explicit Worker(std::size_t max_queued = 8);
    /// Lets the running job finish, drops the queued ones, joins.
    ~Worker() override;
    Worker(const Worker&) = delete;
    Worker& operator=(const Worker&) = delete;

    /// A job that throws is caught and logged; the worker goes on.
    bool submit(std::string name, std::function<void()> job) override;
    std::size_t stop() override;
    [[nodiscard]] Stats stats() const override;

private:
    struct Job {
        std::string name;
        std::function<void()> run;
    };
    void loop();

    const std::size_t max_queued_;
    mutable std::mutex mutex_;
    std::condition_variable wake_;
    std::condition_variable idle_;
    std::deque<Job> queue_;
    bool stopping_ = false;
    bool running_ = false;
    std::string running_name_;
    std::uint64_t done_ = 0, failed_ = 0, refused_ = 0;
    std::thread thread_;  ///< last: started once everything above exists
};

}  // namespace r2d::daemon
