#include "r2d/daemon/worker.hpp"

#include "r2d/common/log.hpp"

#include <exception>
#include <utility>

namespace r2d::daemon {

Worker::Worker(std::size_t max_queued) : max_queued_(max_queued), thread_([this] { loop(); }) {}

Worker::~Worker() { stop(); }

bool Worker::submit(std::string name, std::function<void()> job) {
    {
        std::lock_guard lock(mutex_);
        if (stopping_ || queue_.size() >= max_queued_) {
            ++refused_;
            return false;
        }
        queue_.push_back(Job{std::move(name), std::move(job)});
    }
    wake_.notify_one();
    return true;
}

std::size_t Worker::stop() {
    std::size_t dropped = 0;
    {
        std::lock_guard lock(mutex_);
        stopping_ = true;
        dropped = queue_.size();
        queue_.clear();
    }
    wake_.notify_all();
    if (thread_.joinable() && thread_.get_id() != std::this_thread::get_id()) thread_.join();
    return dropped;
}

Worker::Stats Worker::stats() const {
    std::lock_guard lock(mutex_);
    return Stats{queue_.size(), running_, running_name_, done_, failed_, refused_};
}

void Worker::loop() {
    const log::Logger logger("worker");
    std::unique_lock lock(mutex_);
    for (;;) {
        wake_.wait(lock, [this] { return stopping_ || !queue_.empty(); });
        if (queue_.empty()) return;  // stopping
        Job job = std::move(queue_.front());
        queue_.pop_front();
        running_ = true;
        running_name_ = job.name;
        lock.unlock();
        bool threw = false;
        try {
            job.run();
        } catch (const std::exception& e) {
            threw = true;
            logger.error("job '" + job.name + "' failed: " + e.what());
        } catch (...) {
            threw = true;
            logger.error("job '" + job.name + "' failed with an unknown exception");
        }
        job.run = nullptr;  // release what the job captured before taking the lock again
        lock.lock();
        running_ = false;
        running_name_.clear();
        ++done_;
        if (threw) ++failed_;
    }
}

bool ManualJobs::submit(std::string name, std::function<void()> job) {
    if (refusing_ || stopped_) {
        ++refused_;
        return false;
    }
    queue_.emplace_back(std::move(name), std::move(job));
    return true;
}

std::size_t ManualJobs::stop() {
    stopped_ = true;
    const std::size_t dropped = queue_.size();
    queue_.clear();
    return dropped;
}

JobQueue::Stats ManualJobs::stats() const { return Stats{queue_.size(), false, {}, done_, 0, refused_}; }

std::size_t ManualJobs::run_all() {
    std::size_t ran = 0;
    while (!queue_.empty()) {
        auto job = std::move(queue_.front().second);
        queue_.pop_front();
        job();
        ++done_;
        ++ran;
    }
    return ran;
}

}  // namespace r2d::daemon
