#include "map_prefetcher.hpp"

#include <pthread.h>

#include <utility>

namespace dse::internal {

MapPrefetcher::MapPrefetcher(const RoadModel& road, const Route& route,
                             const FeatureMapParams& params)
    : road_(road), route_(route), spare_(params), thread_([this] { run(); }) {}

MapPrefetcher::~MapPrefetcher() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stop_ = true;
    has_pending_ = false;
  }
  wake_.notify_all();
  thread_.join();
}

void MapPrefetcher::request(const Placement& place) {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (busy_ && building_ == place) return;
    if (!busy_ && ready_ && spare_.built_placement() == place) return;
    if (has_pending_ && pending_ == place) return;
    pending_ = place;
    has_pending_ = true;
  }
  wake_.notify_one();
}

MapPrefetcher::Take MapPrefetcher::take(const Placement& place, FeatureMaps* maps) {
  std::unique_lock<std::mutex> lock(mutex_);
  Take how = Take::kReady;
  bool restore = false;
  if (busy_ && building_ == place) {
    // Hold a newer request back until this window is taken, or the thread could start it (and
    // rewrite these rasters) between finishing this build and this call waking up.
    restore = has_pending_ && pending_ != place;
    has_pending_ = false;
    done_.wait(lock, [this] { return !busy_; });
    how = Take::kWaited;
  }
  if (!busy_ && ready_ && spare_.built_placement() == place) {
    std::swap(*maps, spare_);  // moves of vectors and cv::Mat: no allocation
    ready_ = false;
    if (has_pending_ && pending_ == place) has_pending_ = false;
  } else {
    how = Take::kMissed;
  }
  if (restore) has_pending_ = true;
  lock.unlock();
  if (restore) wake_.notify_one();
  return how;
}

void MapPrefetcher::wait_idle() {
  std::unique_lock<std::mutex> lock(mutex_);
  done_.wait(lock, [this] { return !busy_ && !has_pending_; });
}

void MapPrefetcher::clear() {
  std::unique_lock<std::mutex> lock(mutex_);
  has_pending_ = false;
  done_.wait(lock, [this] { return !busy_; });
  ready_ = false;
}

int MapPrefetcher::builds() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return builds_;
}

void MapPrefetcher::run() {
  pthread_setname_np(pthread_self(), "dse-prefetch");  // shows in top -H, gdb and perf
  std::unique_lock<std::mutex> lock(mutex_);
  for (;;) {
    wake_.wait(lock, [this] { return stop_ || has_pending_; });
    if (stop_) return;
    building_ = pending_;
    has_pending_ = false;
    busy_ = true;
    ready_ = false;
    lock.unlock();
    bool ok = true;
    try {
      spare_.build(road_, route_, building_);
    } catch (...) {
      ok = false;  // e.g. OpenCV out of memory: the cycle that needs the window builds it itself
    }
    lock.lock();
    busy_ = false;
    ready_ = ok;
    builds_ += ok ? 1 : 0;
    done_.notify_all();
  }
}

}  // namespace dse::internal
