// Local rasters around the ego, built with OpenCV distance transforms, sampled bilinearly.
#pragma once

#include <array>
#include <cstdint>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "dse/road_model.hpp"

namespace dse {

/// Raster window parameters.
struct FeatureMapParams {
  double resolution_m{0.2};   ///< Cell size; must be positive.
  double size_m{120.0};       ///< Side of the square window; must exceed 10 resolutions.
  double look_ahead_m{35.0};  ///< The window centre lies this far ahead of the ego.
  /// Grid on which the window centre and the rasterised route range are snapped: the window
  /// moves in these steps, and is a function of the ego state alone (not of the history), so
  /// a replay from any cycle gives bit-identical features. Must be positive.
  double recentre_distance_m{10.0};
  double route_behind_m{40.0};  ///< Route part rasterised behind the ego's arc length.
  double route_ahead_m{160.0};  ///< ... and ahead of it (keeps far route parts out).
  void validate() const;
};

/// Channels of the interleaved raster; each cell holds all of them contiguously.
enum MapChannel : int {
  kChLateral = 0,     ///< signed lateral offset to the route centreline, m (left positive)
  kChDirCos = 1,      ///< cos of the route heading at the nearest centreline point
  kChDirSin = 2,      ///< sin of the same
  kChRouteS = 3,      ///< route arc length of the nearest centreline point, m
  kChCurb = 4,        ///< Euclidean distance to the nearest road boundary, m
  kChObject = 5,      ///< Euclidean distance to the nearest static object (0 inside), m
  kChDrivable = 6,    ///< 1 inside any lane, 0 outside
  kChSpeedLimit = 7,  ///< reference speed of the route there (Route::reference_speed), m/s
  kChHalfWidth = 8,   ///< half width of the nearest route lane, m
  kNumChannels = 9,
};

const std::array<std::string, kNumChannels>& map_channel_names();

/// The window's rasters. The rasters are sized once at construction and `sample` never
/// allocates; `build` reuses the rasters and its own scratch, but OpenCV's distance transforms
/// and drawing allocate temporaries, so a cycle that rebuilds the window allocates (a few hundred
/// small blocks), a cycle that reuses it does not.
class FeatureMaps {
 public:
  explicit FeatureMaps(FeatureMapParams params = {});

  const FeatureMapParams& params() const { return params_; }
  int cells() const { return n_; }
  /// World coordinates of the window's lower-left corner.
  double origin_x() const { return x0_; }
  double origin_y() const { return y0_; }
  bool built() const { return built_; }
  double build_ms() const { return build_ms_; }
  /// Rasterisations into these rasters (a planner with prefetch_maps swaps two sets of them).
  int builds() const { return builds_; }

  /// Where a window lies: its snapped centre and the snapped start of its route range. The
  /// rasters are a function of the placement, the road and the route alone, so two windows built
  /// at equal placements are bit-identical (what lets a window be built ahead, on another thread).
  struct Placement {
    double cx{0.0}, cy{0.0}, s_lo{0.0};
    bool operator==(const Placement& o) const { return cx == o.cx && cy == o.cy && s_lo == o.s_lo; }
    bool operator!=(const Placement& o) const { return !(*this == o); }
  };
  /// The placement of the window for an ego at (x, y, yaw) with route arc length s_ego: the
  /// centre look_ahead_m ahead of the ego and the route range from s_ego - route_behind_m, both
  /// snapped to the recentre_distance_m grid.
  Placement placement(double x, double y, double yaw, double s_ego) const;
  /// The placement of the built window (meaningless before the first build).
  Placement built_placement() const { return {centre_x_, centre_y_, route_lo_}; }

  /// True if the window for an ego at (x, y, yaw) with route arc length s_ego differs from the
  /// built one (its snapped centre or snapped route range changed).
  bool needs_rebuild(double x, double y, double yaw, double s_ego) const;
  /// Rasterises the road and the route part from snap(s_ego - behind) to that + behind + ahead
  /// around the snapped wanted centre (look_ahead_m ahead of the ego). Records build_ms().
  void build(const RoadModel& road, const Route& route, double x, double y, double yaw,
             double s_ego) {
    build(road, route, placement(x, y, yaw, s_ego));
  }
  /// Rasterises the window at `place`. Records build_ms().
  void build(const RoadModel& road, const Route& route, const Placement& place);

  /// Bilinear sample of all channels at (x, y); false (out untouched) outside the window.
  inline bool sample(double x, double y, float* out) const {
    Cell c;
    if (!locate(x, y, &c)) return false;
    for (int ch = 0; ch < kNumChannels; ++ch) out[ch] = c.at(ch);
    return true;
  }

  /// Bilinear sample of the curb and object clearances only (kChCurb, kChObject) at (x, y), as
  /// sample() would give them; false (outputs untouched) outside the window.
  inline bool sample_clearance(double x, double y, float* curb, float* object) const {
    Cell c;
    if (!locate(x, y, &c)) return false;
    *curb = c.at(kChCurb);
    *object = c.at(kChObject);
    return true;
  }

  /// One channel as an (n, n) float image, row = y index (row 0 at origin_y). A copy.
  cv::Mat channel(int channel) const;

 private:
  /// The four raster cells around a point and their bilinear weights.
  struct Cell {
    const float *c00, *c01, *c10, *c11;
    float w00, w01, w10, w11;
    float at(int ch) const { return w00 * c00[ch] + w01 * c01[ch] + w10 * c10[ch] + w11 * c11[ch]; }
  };
  /// The cell of (x, y); false outside the window.
  inline bool locate(double x, double y, Cell* c) const {
    const double gx = (x - x0_) * inv_res_ - 0.5;
    const double gy = (y - y0_) * inv_res_ - 0.5;
    if (!(gx >= 0.0 && gy >= 0.0 && gx < n_ - 1 && gy < n_ - 1)) return false;
    const int ix = static_cast<int>(gx), iy = static_cast<int>(gy);
    const float fx = static_cast<float>(gx - ix), fy = static_cast<float>(gy - iy);
    c->c00 = data_.data() + (static_cast<size_t>(iy) * n_ + ix) * kNumChannels;
    c->c01 = c->c00 + kNumChannels;
    c->c10 = c->c00 + static_cast<size_t>(n_) * kNumChannels;
    c->c11 = c->c10 + kNumChannels;
    c->w00 = (1 - fx) * (1 - fy);
    c->w01 = fx * (1 - fy);
    c->w10 = (1 - fx) * fy;
    c->w11 = fx * fy;
    return true;
  }

  FeatureMapParams params_;
  int n_{0};
  double inv_res_{0.0};
  double x0_{0.0}, y0_{0.0};
  double centre_x_{0.0}, centre_y_{0.0};
  double route_lo_{0.0};
  bool built_{false};
  double build_ms_{0.0};
  int builds_{0};
  std::vector<float> data_;  // n * n * kNumChannels, interleaved
  // Scratch images reused across builds.
  cv::Mat centre_src_, curb_src_, object_src_, drivable_, dist_, labels_, curb_dist_, obj_dist_;
  struct CentreSample {
    float s, cos, sin, x, y, vref, halfw;
  };
  std::vector<CentreSample> label_samples_;  // indexed by OpenCV label
  std::vector<CentreSample> samples_;
  std::vector<int> sample_pixel_;
  std::vector<cv::Point> poly_;  // drawing scratch, reused across builds
};

}  // namespace dse
