#include "dse/scenario.hpp"

#include <cmath>
#include <nlohmann/json.hpp>
#include <stdexcept>

#include "dse/check.hpp"
#include "dse/json_file.hpp"

namespace dse {

namespace {

using nlohmann::json;

[[noreturn]] void fail(const std::string& path, const std::string& what) {
  throw std::invalid_argument("Scenario::from_json(): " + path + " " + what);
}

const json& field(const json& obj, const std::string& path, const char* key) {
  if (!obj.is_object()) fail(path, "must be an object, got " + std::string(obj.type_name()));
  const auto it = obj.find(key);
  if (it == obj.end()) fail(path + "." + key, "is missing");
  return *it;
}

double number(const json& value, const std::string& path) {
  if (!value.is_number()) fail(path, "must be a number, got " + value.dump());
  const double x = value.get<double>();
  if (!std::isfinite(x)) fail(path, "must be finite, got " + format_value(x));
  return x;
}

double number(const json& obj, const std::string& path, const char* key) {
  return number(field(obj, path, key), path + "." + key);
}

double number_or(const json& obj, const std::string& path, const char* key, double fallback) {
  return obj.contains(key) ? number(obj, path, key) : fallback;
}

double positive(const json& obj, const std::string& path, const char* key) {
  const double x = number(obj, path, key);
  if (!(x > 0.0)) fail(path + "." + key, "must be positive, got " + format_value(x));
  return x;
}

int integer(const json& value, const std::string& path) {
  if (!value.is_number_integer()) fail(path, "must be an integer, got " + value.dump());
  return value.get<int>();
}

int integer(const json& obj, const std::string& path, const char* key) {
  return integer(field(obj, path, key), path + "." + key);
}

const json& array(const json& value, const std::string& path) {
  if (!value.is_array()) fail(path, "must be an array, got " + std::string(value.type_name()));
  return value;
}

const json& optional_array(const json& obj, const std::string& path, const char* key) {
  static const json empty = json::array();
  if (!obj.contains(key)) return empty;
  return array(obj.at(key), path + "." + key);
}

std::optional<int> optional_id(const json& obj, const std::string& path, const char* key) {
  if (!obj.contains(key) || obj.at(key).is_null()) return std::nullopt;
  return integer(obj.at(key), path + "." + key);
}

Polyline polyline(const json& value, const std::string& path) {
  array(value, path);
  std::vector<Point2> points;
  for (size_t i = 0; i < value.size(); ++i) {
    const std::string p = path + "[" + std::to_string(i) + "]";
    const json& pt = value[i];
    if (!pt.is_array() || pt.size() != 2) fail(p, "must be a pair [x, y], got " + pt.dump());
    points.emplace_back(number(pt[0], p + "[0]"), number(pt[1], p + "[1]"));
  }
  try {
    return Polyline(std::move(points));
  } catch (const std::invalid_argument& e) {
    fail(path, std::string("is not a valid polyline: ") + e.what());
  }
}

json points_json(const Polyline& line) {
  json out = json::array();
  for (const Point2& p : line.points()) out.push_back({p.x(), p.y()});
  return out;
}

json id_or_null(const std::optional<int>& id) { return id ? json(*id) : json(nullptr); }

Scenario from_doc(const json& doc);

}  // namespace

Scenario Scenario::from_json(const std::string& text) {
  return from_doc(parse_json_text(text, "Scenario::from_json()"));
}

Scenario Scenario::load(const std::string& path) {
  const json doc = read_json_file(path, "Scenario::load(): " + path);
  try {
    return from_doc(doc);
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument(path + ": " + e.what());
  }
}

namespace {

Scenario from_doc(const json& doc) {
  const std::string root = "scenario";
  const json& format = field(doc, root, "format");
  if (format != "dse-scenario") {
    fail(root + ".format", "must be \"dse-scenario\", got " + format.dump());
  }
  const int version = integer(doc, root, "version");
  if (version < 1 || version > kScenarioFormatVersion) {
    fail(root + ".version", "must be in [1, " + std::to_string(kScenarioFormatVersion) + "], got " +
                                std::to_string(version) + " (written by another dse version?)");
  }
  Scenario sc;
  if (doc.contains("name") && doc.at("name").is_string()) sc.name = doc.at("name");

  std::vector<Lane> lanes;
  const json& jlanes = array(field(doc, root, "lanes"), "lanes");
  if (jlanes.empty()) fail("lanes", "must hold at least one lane, got 0");
  for (size_t i = 0; i < jlanes.size(); ++i) {
    const std::string p = "lanes[" + std::to_string(i) + "]";
    const json& jl = jlanes[i];
    Lane lane;
    lane.id = integer(jl, p, "id");
    lane.centerline = polyline(field(jl, p, "centerline"), p + ".centerline");
    lane.width_m = positive(jl, p, "width_m");
    lane.speed_limit_mps = positive(jl, p, "speed_limit_mps");
    const json& succ = optional_array(jl, p, "successors");
    for (size_t k = 0; k < succ.size(); ++k) {
      lane.successors.push_back(integer(succ[k], p + ".successors[" + std::to_string(k) + "]"));
    }
    lane.left = optional_id(jl, p, "left");
    lane.right = optional_id(jl, p, "right");
    lanes.push_back(std::move(lane));
  }
  std::vector<Boundary> boundaries;
  const json& jb = optional_array(doc, root, "boundaries");
  for (size_t i = 0; i < jb.size(); ++i) {
    const std::string p = "boundaries[" + std::to_string(i) + "]";
    boundaries.push_back(
        {integer(jb[i], p, "id"), polyline(field(jb[i], p, "points"), p + ".points")});
  }
  std::vector<StopLine> stops;
  const json& js = optional_array(doc, root, "stop_lines");
  for (size_t i = 0; i < js.size(); ++i) {
    const std::string p = "stop_lines[" + std::to_string(i) + "]";
    StopLine stop;
    stop.id = integer(js[i], p, "id");
    stop.lane = integer(js[i], p, "lane");
    stop.s_m = number(js[i], p, "s_m");
    if (js[i].contains("light") && !js[i].at("light").is_null()) {
      const json& jl = js[i].at("light");
      const std::string lp = p + ".light";
      TrafficLight light;
      light.cycle_s = positive(jl, lp, "cycle_s");
      light.offset_s = number_or(jl, lp, "offset_s", 0.0);
      light.green_s = number(jl, lp, "green_s");
      light.yellow_s = number_or(jl, lp, "yellow_s", 0.0);
      try {
        light.validate(lp);
      } catch (const std::invalid_argument& e) {
        throw std::invalid_argument(std::string("Scenario::from_json(): ") + e.what());
      }
      stop.light = light;
    }
    stops.push_back(stop);
  }
  std::vector<StaticObject> objects;
  const json& jo = optional_array(doc, root, "objects");
  for (size_t i = 0; i < jo.size(); ++i) {
    const std::string p = "objects[" + std::to_string(i) + "]";
    objects.push_back({integer(jo[i], p, "id"), number(jo[i], p, "x"), number(jo[i], p, "y"),
                       number(jo[i], p, "yaw"), positive(jo[i], p, "length_m"),
                       positive(jo[i], p, "width_m")});
  }
  try {
    sc.road =
        RoadModel(std::move(lanes), std::move(boundaries), std::move(stops), std::move(objects));
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument(std::string("Scenario::from_json(): ") + e.what());
  }

  const json& ju = optional_array(doc, root, "road_users");
  for (size_t i = 0; i < ju.size(); ++i) {
    const std::string p = "road_users[" + std::to_string(i) + "]";
    RoadUser user;
    user.id = integer(ju[i], p, "id");
    user.length_m = positive(ju[i], p, "length_m");
    user.width_m = positive(ju[i], p, "width_m");
    const json& jt = array(field(ju[i], p, "trajectory"), p + ".trajectory");
    if (jt.empty()) fail(p + ".trajectory", "must hold at least one row, got 0");
    for (size_t k = 0; k < jt.size(); ++k) {
      const std::string rp = p + ".trajectory[" + std::to_string(k) + "]";
      if (!jt[k].is_array() || jt[k].size() != 5) {
        fail(rp, "must be a row [t, x, y, yaw, v], got " + jt[k].dump());
      }
      RoadUserSample s{number(jt[k][0], rp + "[0]"), number(jt[k][1], rp + "[1]"),
                       number(jt[k][2], rp + "[2]"), number(jt[k][3], rp + "[3]"),
                       number(jt[k][4], rp + "[4]")};
      check_coordinate(s.x, s.y, "Scenario::from_json(): " + rp + " (x, y)");
      if (!user.trajectory.empty() && !(s.t > user.trajectory.back().t)) {
        fail(rp + "[0]", "time must increase strictly, got " + format_value(s.t) + " after " +
                             format_value(user.trajectory.back().t));
      }
      user.trajectory.push_back(s);
    }
    sc.road_users.push_back(std::move(user));
  }

  const json& jr = array(field(doc, root, "route"), "route");
  for (size_t i = 0; i < jr.size(); ++i) {
    sc.route_lanes.push_back(integer(jr[i], "route[" + std::to_string(i) + "]"));
  }
  try {
    (void)sc.route();
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument(std::string("Scenario::from_json(): ") + e.what());
  }
  const json& je = field(doc, root, "ego");
  sc.ego.x = number(je, "ego", "x");
  sc.ego.y = number(je, "ego", "y");
  sc.ego.yaw = number(je, "ego", "yaw");
  check_coordinate(sc.ego.x, sc.ego.y, "Scenario::from_json(): ego (x, y)");
  sc.ego.v = number(je, "ego", "v");
  if (sc.ego.v < 0.0) fail("ego.v", "must be >= 0, got " + format_value(sc.ego.v));
  // Version 2: the start's acceleration and steering (version 1 starts with both at zero).
  if (version >= 2) {
    sc.ego.a = number_or(je, "ego", "a", 0.0);
    sc.ego.steer = number_or(je, "ego", "steer", 0.0);
  } else if (je.contains("a") || je.contains("steer")) {
    fail("ego", "has a or steer, which need format version 2, got version 1");
  }

  const json& jseg = optional_array(doc, root, "segments");
  for (size_t i = 0; i < jseg.size(); ++i) {
    const std::string p = "segments[" + std::to_string(i) + "]";
    Segment seg{integer(jseg[i], p, "id"), number(jseg[i], p, "s_start_m"),
                number(jseg[i], p, "s_end_m"), integer(jseg[i], p, "situation")};
    if (seg.situation < 1 || seg.situation > 4) {
      fail(p + ".situation", "must be in 1..4, got " + std::to_string(seg.situation));
    }
    if (!(seg.s_end_m > seg.s_start_m)) {
      fail(p + ".s_end_m", "must exceed s_start_m, got " + format_value(seg.s_end_m));
    }
    sc.segments.push_back(seg);
  }
  return sc;
}

}  // namespace

std::string Scenario::to_json() const {
  json doc;
  doc["format"] = "dse-scenario";
  doc["version"] = kScenarioFormatVersion;
  doc["name"] = name;
  doc["lanes"] = json::array();
  for (const Lane& lane : road.lanes()) {
    doc["lanes"].push_back({{"id", lane.id},
                            {"centerline", points_json(lane.centerline)},
                            {"width_m", lane.width_m},
                            {"speed_limit_mps", lane.speed_limit_mps},
                            {"successors", lane.successors},
                            {"left", id_or_null(lane.left)},
                            {"right", id_or_null(lane.right)}});
  }
  doc["boundaries"] = json::array();
  for (const Boundary& b : road.boundaries()) {
    doc["boundaries"].push_back({{"id", b.id}, {"points", points_json(b.points)}});
  }
  doc["stop_lines"] = json::array();
  for (const StopLine& s : road.stop_lines()) {
    json js = {{"id", s.id}, {"lane", s.lane}, {"s_m", s.s_m}};
    if (s.light) {
      js["light"] = {{"cycle_s", s.light->cycle_s},
                     {"offset_s", s.light->offset_s},
                     {"green_s", s.light->green_s},
                     {"yellow_s", s.light->yellow_s}};
    }
    doc["stop_lines"].push_back(js);
  }
  doc["objects"] = json::array();
  for (const StaticObject& o : road.objects()) {
    doc["objects"].push_back({{"id", o.id},
                              {"x", o.x},
                              {"y", o.y},
                              {"yaw", o.yaw},
                              {"length_m", o.length_m},
                              {"width_m", o.width_m}});
  }
  doc["road_users"] = json::array();
  for (const RoadUser& u : road_users) {
    json rows = json::array();
    for (const RoadUserSample& s : u.trajectory) rows.push_back({s.t, s.x, s.y, s.yaw, s.v});
    doc["road_users"].push_back(
        {{"id", u.id}, {"length_m", u.length_m}, {"width_m", u.width_m}, {"trajectory", rows}});
  }
  doc["route"] = route_lanes;
  doc["ego"] = {{"x", ego.x}, {"y", ego.y}, {"yaw", ego.yaw},
                {"v", ego.v}, {"a", ego.a}, {"steer", ego.steer}};
  doc["segments"] = json::array();
  for (const Segment& s : segments) {
    doc["segments"].push_back({{"id", s.id},
                               {"s_start_m", s.s_start_m},
                               {"s_end_m", s.s_end_m},
                               {"situation", s.situation}});
  }
  return doc.dump(1);
}

}  // namespace dse
