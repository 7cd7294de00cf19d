// A scenario: road model, route, initial ego state, other road users, situation segments; and
// its versioned JSON format (docs/scenario-format.md).
#pragma once

#include <string>
#include <vector>

#include "dse/predictor.hpp"
#include "dse/road_model.hpp"
#include "dse/types.hpp"

namespace dse {

/// Version 2 adds the ego's start acceleration and steering (`ego.a`, `ego.steer`); version 1
/// files are still read (both zero).
inline constexpr int kScenarioFormatVersion = 2;

/// A situation label over a route interval (DESIGN.md "Situations": 1..4).
struct Segment {
  int id{0};
  double s_start_m{0.0};
  double s_end_m{0.0};
  int situation{4};
};

struct Scenario {
  std::string name;
  RoadModel road;
  std::vector<int> route_lanes;
  VehicleState ego;
  std::vector<RoadUser> road_users;
  std::vector<Segment> segments;

  Route route() const { return Route(road, route_lanes); }

  /// Parses the JSON text; throws std::invalid_argument "Scenario::from_json(): <path>: ..."
  /// naming the offending field (e.g. "lanes[2].width_m must be positive, got -1"), a duplicate
  /// key, text that is not UTF-8 or nests deeper than kMaxJsonDepth (json_file.hpp).
  static Scenario from_json(const std::string& text);
  /// Reads a file; throws std::invalid_argument naming the file when it cannot be read (missing,
  /// a directory, empty) or parsed.
  static Scenario load(const std::string& path);
  std::string to_json() const;
};

}  // namespace dse
