// A small persistent thread pool for the planner's per-cycle parallel loop: no thread creation
// and no allocation per cycle.
#pragma once

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <mutex>
#include <thread>
#include <vector>

namespace dse {

class ThreadPool {
 public:
  /// `threads` >= 1 in total, the calling thread included.
  explicit ThreadPool(int threads);
  ~ThreadPool();
  ThreadPool(const ThreadPool&) = delete;
  ThreadPool& operator=(const ThreadPool&) = delete;

  int num_threads() const { return static_cast<int>(workers_.size()) + 1; }

  /// Calls f(unit, thread) for every unit in [0, n), units handed out dynamically to all
  /// threads; returns when all are done. Units must write disjoint outputs.
  template <class F>
  void parallel_for(int n, F& f) {
    run(
        n, [](void* ctx, int unit, int thread) { (*static_cast<F*>(ctx))(unit, thread); }, &f);
  }

 private:
  using Fn = void (*)(void*, int, int);
  void run(int n, Fn fn, void* ctx);
  void work(int thread);
  void worker_loop(int thread);

  std::vector<std::thread> workers_;
  std::mutex mutex_;
  std::condition_variable start_cv_, done_cv_;
  uint64_t generation_{0};
  int busy_{0};
  bool stop_{false};
  std::atomic<int> next_{0};
  int n_{0};
  Fn fn_{nullptr};
  void* ctx_{nullptr};
};

}  // namespace dse
