#include "dse/feature_maps.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <opencv2/imgproc.hpp>
#include <stdexcept>

#include "dse/check.hpp"
#include "dse/types.hpp"

namespace dse {

namespace {
constexpr int kShift = 4;        // sub-pixel bits for OpenCV drawing
constexpr float kFar = 1000.0f;  // distance used where nothing of a kind lies in the window
}  // namespace

void FeatureMapParams::validate() const {
  auto require = [](bool ok, const char* field, const char* rule, double value) {
    dse::require(ok, "FeatureMapParams", field, rule, value);
  };
  require(resolution_m > 0.0, "resolution_m", "be positive", resolution_m);
  require(size_m >= 10.0 * resolution_m, "size_m", "be at least 10 resolutions", size_m);
  require(size_m / resolution_m <= 8192.0, "size_m", "be at most 8192 resolutions", size_m);
  require(look_ahead_m >= 0.0 && look_ahead_m < 0.5 * size_m, "look_ahead_m",
          "be in [0, size_m / 2)", look_ahead_m);
  require(recentre_distance_m > 0.0, "recentre_distance_m", "be positive", recentre_distance_m);
  require(route_behind_m >= 0.0, "route_behind_m", "be >= 0", route_behind_m);
  require(route_ahead_m > 0.0, "route_ahead_m", "be positive", route_ahead_m);
}

const std::array<std::string, kNumChannels>& map_channel_names() {
  static const std::array<std::string, kNumChannels> names = {
      "lateral", "dir_cos",  "dir_sin",     "route_s",   "curb",
      "object",  "drivable", "speed_limit", "half_width"};
  return names;
}

FeatureMaps::FeatureMaps(FeatureMapParams params) : params_(params) {
  params_.validate();
  n_ = static_cast<int>(std::lround(params_.size_m / params_.resolution_m));
  inv_res_ = 1.0 / params_.resolution_m;
  data_.assign(static_cast<size_t>(n_) * n_ * kNumChannels, 0.0f);
  centre_src_.create(n_, n_, CV_8U);
  curb_src_.create(n_, n_, CV_8U);
  object_src_.create(n_, n_, CV_8U);
  drivable_.create(n_, n_, CV_8U);
}

FeatureMaps::Placement FeatureMaps::placement(double x, double y, double yaw, double s_ego) const {
  const double g = params_.recentre_distance_m;
  const double cx = x + params_.look_ahead_m * std::cos(yaw);
  const double cy = y + params_.look_ahead_m * std::sin(yaw);
  return {std::round(cx / g) * g, std::round(cy / g) * g,
          std::max(0.0, std::floor((s_ego - params_.route_behind_m) / g) * g)};
}

bool FeatureMaps::needs_rebuild(double x, double y, double yaw, double s_ego) const {
  if (!built_) return true;
  const Placement p = placement(x, y, yaw, s_ego);
  return p.cx != centre_x_ || p.cy != centre_y_ || p.s_lo != route_lo_;
}

void FeatureMaps::build(const RoadModel& road, const Route& route, const Placement& place) {
  const auto start = std::chrono::steady_clock::now();
  const double res = params_.resolution_m;
  centre_x_ = place.cx;
  centre_y_ = place.cy;
  route_lo_ = place.s_lo;
  // Snap the origin to the grid so that rebuilt windows sample the same cell centres.
  x0_ = std::floor((centre_x_ - 0.5 * params_.size_m) / res) * res;
  y0_ = std::floor((centre_y_ - 0.5 * params_.size_m) / res) * res;
  auto to_px = [&](const Point2& p) {
    return cv::Point(static_cast<int>(std::lround(((p.x() - x0_) / res - 0.5) * (1 << kShift))),
                     static_cast<int>(std::lround(((p.y() - y0_) / res - 0.5) * (1 << kShift))));
  };
  const double margin = 5.0;
  auto in_window = [&](const Point2& p, double pad) {
    return p.x() >= x0_ - pad && p.y() >= y0_ - pad && p.x() <= x0_ + params_.size_m + pad &&
           p.y() <= y0_ + params_.size_m + pad;
  };
  auto line_near_window = [&](const Polyline& line, double pad) {
    for (const Point2& p : line.points()) {
      if (in_window(p, pad)) return true;
    }
    // Long segments may cross the window without a vertex inside: test segment midpoints too.
    const auto& pts = line.points();
    for (size_t i = 0; i + 1 < pts.size(); ++i) {
      const double seg = (pts[i + 1] - pts[i]).norm();
      if (in_window(0.5 * (pts[i] + pts[i + 1]), pad + 0.5 * seg)) return true;
    }
    return false;
  };

  // --- route centreline: one zero pixel per sample, labelled distance transform ---
  centre_src_.setTo(255);
  samples_.clear();
  sample_pixel_.clear();
  const double s_lo = route_lo_;
  const double s_hi =
      std::min(route.length(), s_lo + params_.route_behind_m + params_.route_ahead_m);
  const double ds = 0.5 * res;
  const int num_samples = static_cast<int>(std::floor((s_hi - s_lo) / ds)) + 1;
  for (int k = 0; k < num_samples; ++k) {
    const double s = s_lo + k * ds;  // no accumulated rounding: equal windows, equal samples
    const Point2 p = route.centerline().point_at(s);
    const int px = static_cast<int>(std::floor((p.x() - x0_) / res));
    const int py = static_cast<int>(std::floor((p.y() - y0_) / res));
    if (px < 0 || py < 0 || px >= n_ || py >= n_) continue;
    uchar& cell = centre_src_.at<uchar>(py, px);
    if (cell == 0) continue;  // the first sample of a cell stands for it
    cell = 0;
    const double h = route.centerline().heading_at(s);
    const Lane& lane = route.lane_at(s);
    samples_.push_back({static_cast<float>(s), static_cast<float>(std::cos(h)),
                        static_cast<float>(std::sin(h)), static_cast<float>(p.x()),
                        static_cast<float>(p.y()), static_cast<float>(route.reference_speed(s)),
                        static_cast<float>(0.5 * lane.width_m)});
    sample_pixel_.push_back(py * n_ + px);
  }
  const bool has_route = !samples_.empty();
  if (has_route) {
    cv::distanceTransform(centre_src_, dist_, labels_, cv::DIST_L2, cv::DIST_MASK_5,
                          cv::DIST_LABEL_PIXEL);
    int max_label = 0;
    for (int pix : sample_pixel_) max_label = std::max(max_label, labels_.at<int>(pix));
    label_samples_.assign(static_cast<size_t>(max_label) + 1, samples_.front());
    for (size_t i = 0; i < samples_.size(); ++i) {
      label_samples_[labels_.at<int>(sample_pixel_[i])] = samples_[i];
    }
  }

  // --- curbs ---
  curb_src_.setTo(255);
  bool has_curb = false;
  std::vector<cv::Point>& pts = poly_;
  for (const Boundary& b : road.boundaries()) {
    if (!line_near_window(b.points, margin)) continue;
    pts.clear();
    for (const Point2& p : b.points.points()) pts.push_back(to_px(p));
    cv::polylines(curb_src_, pts, false, cv::Scalar(0), 1, cv::LINE_8, kShift);
    has_curb = true;
  }
  if (has_curb) cv::distanceTransform(curb_src_, curb_dist_, cv::DIST_L2, cv::DIST_MASK_PRECISE);

  // --- static objects ---
  object_src_.setTo(255);
  bool has_object = false;
  for (const StaticObject& obj : road.objects()) {
    if (!in_window({obj.x, obj.y}, margin + obj.length_m)) continue;
    pts.clear();
    for (const Point2& c : obj.corners()) pts.push_back(to_px(c));
    cv::fillConvexPoly(object_src_, pts, cv::Scalar(0), cv::LINE_8, kShift);
    has_object = true;
  }
  if (has_object) {
    cv::distanceTransform(object_src_, obj_dist_, cv::DIST_L2, cv::DIST_MASK_PRECISE);
  }

  // --- drivable area: every lane as quads per centreline segment plus discs at the joints ---
  drivable_.setTo(0);
  for (const Lane& lane : road.lanes()) {
    if (!line_near_window(lane.centerline, margin + lane.width_m)) continue;
    const auto& c = lane.centerline.points();
    const double hw = 0.5 * lane.width_m;
    for (size_t i = 0; i + 1 < c.size(); ++i) {
      const Point2 u = (c[i + 1] - c[i]).normalized();
      const Point2 nrm(-u.y(), u.x());
      const cv::Point quad[4] = {to_px(c[i] + hw * nrm), to_px(c[i + 1] + hw * nrm),
                                 to_px(c[i + 1] - hw * nrm), to_px(c[i] - hw * nrm)};
      cv::fillConvexPoly(drivable_, quad, 4, cv::Scalar(1), cv::LINE_8, kShift);
      if (i > 0) {
        cv::circle(drivable_, to_px(c[i]), static_cast<int>(hw / res * (1 << kShift)),
                   cv::Scalar(1), cv::FILLED, cv::LINE_8, kShift);
      }
    }
  }

  // --- interleave ---
  for (int iy = 0; iy < n_; ++iy) {
    const double qy = y0_ + (iy + 0.5) * res;
    for (int ix = 0; ix < n_; ++ix) {
      const double qx = x0_ + (ix + 0.5) * res;
      float* cell = data_.data() + (static_cast<size_t>(iy) * n_ + ix) * kNumChannels;
      if (has_route) {
        const CentreSample& c = label_samples_[labels_.at<int>(iy, ix)];
        const double dx = qx - c.x, dy = qy - c.y;
        cell[kChLateral] = static_cast<float>(c.cos * dy - c.sin * dx);
        cell[kChDirCos] = c.cos;
        cell[kChDirSin] = c.sin;
        cell[kChRouteS] = static_cast<float>(c.s + c.cos * dx + c.sin * dy);
        cell[kChSpeedLimit] = c.vref;
        cell[kChHalfWidth] = c.halfw;
      } else {
        cell[kChLateral] = kFar;
        cell[kChDirCos] = 1.0f;
        cell[kChDirSin] = 0.0f;
        cell[kChRouteS] = 0.0f;
        cell[kChSpeedLimit] = 0.0f;
        cell[kChHalfWidth] = 0.0f;
      }
      cell[kChCurb] = has_curb ? curb_dist_.at<float>(iy, ix) * static_cast<float>(res) : kFar;
      cell[kChObject] = has_object ? obj_dist_.at<float>(iy, ix) * static_cast<float>(res) : kFar;
      cell[kChDrivable] = static_cast<float>(drivable_.at<uchar>(iy, ix));
    }
  }
  built_ = true;
  ++builds_;
  build_ms_ =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
}

cv::Mat FeatureMaps::channel(int channel) const {
  if (channel < 0 || channel >= kNumChannels) {
    throw std::invalid_argument("FeatureMaps::channel(): channel must be in [0, " +
                                std::to_string(kNumChannels) + "), got " + std::to_string(channel));
  }
  cv::Mat out(n_, n_, CV_32F);
  for (int iy = 0; iy < n_; ++iy) {
    for (int ix = 0; ix < n_; ++ix) {
      out.at<float>(iy, ix) = data_[(static_cast<size_t>(iy) * n_ + ix) * kNumChannels + channel];
    }
  }
  return out;
}

}  // namespace dse
