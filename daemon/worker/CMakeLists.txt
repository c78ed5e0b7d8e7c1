# The worker thread for what must never run on the event loop, behind the job queue interface
# (an inline queue runs the same parts deterministically in tests).
add_library(r2d_daemon_worker src/worker.cpp)
target_include_directories(r2d_daemon_worker PUBLIC include)
target_link_libraries(r2d_daemon_worker PRIVATE r2d_common Threads::Threads)
