// Builds the next feature-map window on a background thread, before the vehicle needs it.
//
// A window is a function of its placement, the road and the route alone (FeatureMaps::Placement),
// so a window built here is bit-identical to one the cycle would have built itself: whether a
// cycle finds its window ready, waits for it or builds it, its features are the same. The
// planner asks for the placement its ego will reach next (`request`, at the end of a cycle, so
// the build runs between cycles) and, when a cycle needs a new window, takes it (`take`: a swap,
// no allocation) if it is the one built or being built here.
#pragma once

#include <condition_variable>
#include <mutex>
#include <thread>

#include "dse/feature_maps.hpp"
#include "dse/road_model.hpp"

namespace dse::internal {

class MapPrefetcher {
 public:
  using Placement = FeatureMaps::Placement;
  /// `road` and `route` must outlive the prefetcher and stay unchanged while it lives.
  MapPrefetcher(const RoadModel& road, const Route& route, const FeatureMapParams& params);
  ~MapPrefetcher();  ///< Waits for a build in progress, then stops the thread.
  MapPrefetcher(const MapPrefetcher&) = delete;
  MapPrefetcher& operator=(const MapPrefetcher&) = delete;

  /// Asks for the window at `place` to be built. Returns at once: the build starts now if the
  /// thread is idle, else after the build in progress (a newer request replaces an older one
  /// that has not started). Nothing happens if that window is built or being built already.
  void request(const Placement& place);
  /// How `take` found the window.
  enum class Take { kMissed, kReady, kWaited };
  /// If the window at `place` is built here, swaps it into `maps` (the displaced window becomes
  /// the next build's rasters); if it is being built, waits for the build first. kMissed (maps
  /// untouched) when it is neither: the caller builds it.
  Take take(const Placement& place, FeatureMaps* maps);
  /// Blocks until no build is running or pending (tests, and a deterministic replay's timing).
  void wait_idle();
  /// Drops the built window (e.g. after a planner reset); waits for a build in progress.
  void clear();
  /// Windows built on the thread so far.
  int builds() const;

 private:
  void run();

  const RoadModel& road_;
  const Route& route_;
  FeatureMaps spare_;  // owned by the thread while busy_, else guarded by mutex_
  mutable std::mutex mutex_;
  std::condition_variable wake_, done_;
  Placement building_{};
  Placement pending_{};
  bool busy_{false};
  bool has_pending_{false};
  bool ready_{false};  // spare_ holds a finished window at spare_.built_placement()
  bool stop_{false};
  int builds_{0};
  std::thread thread_;  // last: started once every member above is constructed
};

}  // namespace dse::internal
