#include "dse/scenario.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <functional>
#include <nlohmann/json.hpp>
#include <sstream>

#include "test_scenarios.hpp"

namespace dse {
namespace {

using nlohmann::json;
using ::testing::AllOf;
using ::testing::HasSubstr;
using ::testing::ThrowsMessage;

using test::read_text;

json straight_doc() { return json::parse(read_text(test::data_path("straight.json"))); }

// from_json of the straight scenario after `mutate`.
Scenario parse_mutated(const std::function<void(json&)>& mutate) {
  json doc = straight_doc();
  mutate(doc);
  return Scenario::from_json(doc.dump());
}

TEST(Scenario, LoadsTheStraightExample) {
  const Scenario sc = Scenario::load(test::data_path("straight.json"));
  EXPECT_EQ(sc.name, "straight-two-lanes");
  ASSERT_EQ(sc.road.lanes().size(), 4u);
  EXPECT_EQ(sc.route_lanes, (std::vector<int>{1, 2}));
  EXPECT_DOUBLE_EQ(sc.ego.x, 5.0);
  EXPECT_DOUBLE_EQ(sc.ego.v, 10.0);
  EXPECT_EQ(sc.road.lane(1).left, 3);
  EXPECT_EQ(sc.road.lane(1).right, std::nullopt);
  EXPECT_DOUBLE_EQ(sc.road.lane(2).speed_limit_mps, 13.89);
  ASSERT_EQ(sc.road.boundaries().size(), 2u);
  ASSERT_EQ(sc.road.objects().size(), 1u);
  EXPECT_DOUBLE_EQ(sc.road.objects()[0].width_m, 1.9);
  ASSERT_EQ(sc.segments.size(), 2u);
  EXPECT_EQ(sc.segments[1].situation, 3);
  const Route route = sc.route();
  EXPECT_NEAR(route.length(), 300.0, 1e-9);
  ASSERT_EQ(route.stop_lines().size(), 1u);
  EXPECT_NEAR(route.stop_lines()[0].s_m, 200.0, 1e-9);  // lane 2 starts at 150, line at 50
  const auto& light = *route.stop_lines()[0].stop_line.light;
  EXPECT_EQ(light.state_at(10.0), LightState::kGreen);
  EXPECT_EQ(light.state_at(21.0), LightState::kYellow);
  EXPECT_EQ(light.state_at(30.0), LightState::kRed);
}

TEST(Scenario, LoadsTheCurveExample) {
  const Scenario sc = Scenario::load(test::data_path("curve.json"));
  EXPECT_EQ(sc.name, "left-curve-r20");
  const Route route = sc.route();
  EXPECT_GT(route.length(), 40.0);
  // The route turns left: its end heading is counter-clockwise of its start heading.
  EXPECT_GT(route.centerline().heading_at(route.length()), route.centerline().heading_at(0.0));
}

TEST(Scenario, ToJsonRoundTrips) {
  const Scenario a = Scenario::load(test::data_path("straight.json"));
  const std::string text = a.to_json();
  const Scenario b = Scenario::from_json(text);
  EXPECT_EQ(b.to_json(), text);
  EXPECT_EQ(b.name, a.name);
  ASSERT_EQ(b.road.lanes().size(), a.road.lanes().size());
  for (size_t i = 0; i < a.road.lanes().size(); ++i) {
    const Lane& la = a.road.lanes()[i];
    const Lane& lb = b.road.lanes()[i];
    EXPECT_EQ(lb.id, la.id);
    EXPECT_EQ(lb.centerline.points(), la.centerline.points());
    EXPECT_EQ(lb.width_m, la.width_m);
    EXPECT_EQ(lb.successors, la.successors);
    EXPECT_EQ(lb.left, la.left);
    EXPECT_EQ(lb.right, la.right);
  }
  ASSERT_EQ(b.road.stop_lines().size(), 1u);
  EXPECT_EQ(b.road.stop_lines()[0].light->green_s, 20.0);
  EXPECT_EQ(b.road.objects()[0].x, 90.0);
  EXPECT_EQ(b.route_lanes, a.route_lanes);
  EXPECT_EQ(b.ego.v, a.ego.v);
  EXPECT_EQ(b.segments.size(), a.segments.size());
}

TEST(Scenario, ToJsonRoundTripsRoadUsersAndLightlessStops) {
  test::StraightRoad road;
  road.stop_lines.push_back({4, 1, 30.0, std::nullopt});
  RoadUser user;
  user.id = 9;
  user.length_m = 5.0;
  user.trajectory = {{0.0, 10.0, 0.0, 0.0, 5.0}, {1.0, 15.0, 0.5, 0.1, 5.5}};
  road.users.push_back(user);
  const Scenario a = road.build(test::state_at(1.0, 0.5, 3.0, 0.2));
  const Scenario b = Scenario::from_json(a.to_json());
  ASSERT_EQ(b.road_users.size(), 1u);
  EXPECT_EQ(b.road_users[0].id, 9);
  EXPECT_EQ(b.road_users[0].length_m, 5.0);
  ASSERT_EQ(b.road_users[0].trajectory.size(), 2u);
  EXPECT_EQ(b.road_users[0].trajectory[1].y, 0.5);
  EXPECT_EQ(b.road_users[0].trajectory[1].yaw, 0.1);
  ASSERT_EQ(b.road.stop_lines().size(), 1u);
  EXPECT_FALSE(b.road.stop_lines()[0].light.has_value());
  EXPECT_EQ(b.ego.yaw, 0.2);
  EXPECT_EQ(b.ego.y, 0.5);
}

TEST(Scenario, OptionalSectionsMayBeAbsent) {
  const Scenario sc = parse_mutated([](json& d) {
    for (const char* key :
         {"boundaries", "stop_lines", "objects", "road_users", "segments", "name"}) {
      d.erase(key);
    }
  });
  EXPECT_TRUE(sc.road.boundaries().empty());
  EXPECT_TRUE(sc.road.stop_lines().empty());
  EXPECT_TRUE(sc.segments.empty());
  EXPECT_EQ(sc.name, "");
}

TEST(Scenario, MalformedJsonIsReported) {
  EXPECT_THAT(
      [] { Scenario::from_json("{\"format\": \"dse-scenario\", "); },
      ThrowsMessage<std::invalid_argument>(HasSubstr("Scenario::from_json(): malformed JSON")));
  EXPECT_THAT([] { Scenario::from_json("[1, 2]"); },
              ThrowsMessage<std::invalid_argument>(HasSubstr("must be an object, got array")));
}

// DISABLED: a number out of double range is valid JSON syntax, but nlohmann throws
// json::out_of_range (406, "number overflow parsing '1e999'") and Scenario::from_json() only
// converts json::parse_error (scenario.cpp, the try around json::parse), so the documented
// std::invalid_argument "Scenario::from_json(): ..." becomes a foreign exception type (and, through
// the bindings, not a ValueError). Fix: catch json::exception there.
TEST(Scenario, NumberOverflowIsAnInvalidArgument) {
  std::string text = read_text(test::data_path("straight.json"));
  const std::string key = "\"width_m\": 3.5";
  text.replace(text.find(key), key.size(), "\"width_m\": 1e999");
  EXPECT_THAT([&] { Scenario::from_json(text); },
              ThrowsMessage<std::invalid_argument>(HasSubstr("Scenario::from_json()")));
}

TEST(Scenario, BadDocumentsNameTheField) {
  struct Case {
    std::function<void(json&)> mutate;
    std::string message;
  };
  const std::vector<Case> cases = {
      {[](json& d) { d["format"] = "other"; }, "scenario.format must be \"dse-scenario\""},
      {[](json& d) { d["version"] = 3; }, "scenario.version must be in [1, 2], got 3"},
      {[](json& d) { d["version"] = 0; }, "scenario.version must be in [1, 2], got 0"},
      {[](json& d) {
         d["version"] = 1;
         d["ego"]["a"] = 1.0;
       },
       "ego has a or steer, which need format version 2, got version 1"},
      {[](json& d) {
         d["version"] = 2;
         d["ego"]["steer"] = "x";
       },
       "ego.steer must be a number"},
      {[](json& d) { d["version"] = "1"; }, "scenario.version must be an integer"},
      {[](json& d) { d.erase("lanes"); }, "scenario.lanes is missing"},
      {[](json& d) { d["lanes"] = json::array(); }, "lanes must hold at least one lane, got 0"},
      {[](json& d) { d["lanes"][2].erase("width_m"); }, "lanes[2].width_m is missing"},
      {[](json& d) { d["lanes"][2]["width_m"] = -1; },
       "Scenario::from_json(): lanes[2].width_m must be positive, got -1"},
      {[](json& d) { d["lanes"][0]["speed_limit_mps"] = "fast"; },
       "lanes[0].speed_limit_mps must be a number, got \"fast\""},
      {[](json& d) {
         d["lanes"][0]["centerline"] = json::array({json::array({0, 0})});
       },
       "lanes[0].centerline is not a valid polyline"},
      {[](json& d) { d["lanes"][0]["centerline"][1] = json::array({1}); },
       "lanes[0].centerline[1] must be a pair [x, y]"},
      {[](json& d) { d["lanes"][0]["successors"] = json::array({9}); },
       "lane 1: unknown successor lane 9"},
      {[](json& d) { d["lanes"][1]["id"] = 1; }, "duplicate lane 1"},
      {[](json& d) {
         d["route"] = json::array({1, 4});
       },
       "lane 4 is not a successor of lane 1"},
      {[](json& d) {
         d["route"] = json::array({1, 7});
       },
       "route[1] is unknown lane 7"},
      {[](json& d) { d["route"] = json::array(); }, "the route has no lanes"},
      {[](json& d) { d.erase("ego"); }, "scenario.ego is missing"},
      {[](json& d) { d["ego"].erase("yaw"); }, "ego.yaw is missing"},
      {[](json& d) { d["ego"]["v"] = -2.0; }, "ego.v must be >= 0, got -2"},
      {[](json& d) { d["ego"]["x"] = 1e7; },
       "Scenario::from_json(): ego (x, y) = (1e+07, 0) is farther than 100000 m from the origin"},
      {[](json& d) { d["stop_lines"][0]["s_m"] = 500.0; }, "stop line 1: s_m must be in [0, 150]"},
      {[](json& d) { d["stop_lines"][0]["light"]["green_s"] = 50.0; },
       "stop_lines[0].light.green_s must be in [0, cycle_s], got 50"},
      {[](json& d) { d["objects"][0]["width_m"] = 0; }, "objects[0].width_m must be positive"},
      {[](json& d) { d["segments"][0]["situation"] = 5; },
       "segments[0].situation must be in 1..4, got 5"},
      {[](json& d) { d["segments"][0]["s_end_m"] = -1.0; },
       "segments[0].s_end_m must exceed s_start_m"},
      {[](json& d) {
         d["road_users"] = json::parse(
             R"([{"id": 1, "length_m": 4, "width_m": 2, "trajectory": [[0, 0, 0, 0, 1], [0, 1, 0, 0, 1]]}])");
       },
       "road_users[0].trajectory[1][0] time must increase strictly, got 0 after 0"},
      {[](json& d) {
         d["road_users"] = json::parse(
             R"([{"id": 1, "length_m": 4, "width_m": 2, "trajectory": [[0, 0, 0, 0]]}])");
       },
       "road_users[0].trajectory[0] must be a row [t, x, y, yaw, v]"},
  };
  for (const Case& c : cases) {
    EXPECT_THAT([&] { parse_mutated(c.mutate); },
                ThrowsMessage<std::invalid_argument>(
                    AllOf(HasSubstr("Scenario::from_json(): "), HasSubstr(c.message))))
        << c.message;
  }
}

class ScenarioFile : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = std::filesystem::path(::testing::TempDir()) /
           ("dse_scenario_test_" +
            std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()));
    std::filesystem::create_directories(dir_);
  }
  void TearDown() override { std::filesystem::remove_all(dir_); }
  std::string write(const std::string& name, const std::string& text) {
    const std::string path = (dir_ / name).string();
    std::ofstream(path) << text;
    return path;
  }
  std::filesystem::path dir_;
};

TEST_F(ScenarioFile, MissingFileNamesThePath) {
  const std::string path = (dir_ / "nope.json").string();
  EXPECT_THAT([&] { Scenario::load(path); },
              ThrowsMessage<std::invalid_argument>(
                  HasSubstr("Scenario::load(): " + path + ": cannot read the file")));
}

TEST_F(ScenarioFile, AFolderAnEmptyFileAndNonUtf8BytesAreNamedAsSuch) {
  const std::string folder = (dir_ / "folder.json").string();
  std::filesystem::create_directories(folder);
  const std::string empty = write("empty.json", "");
  const std::string latin1 = write("latin1.json", "{\"format\": \"dse-sc\xe9nario\"}");
  const std::vector<std::pair<std::string, std::string>> cases = {
      {folder, "is a directory, not a file"},
      {empty, "is empty (0 bytes)"},
      {latin1, "is not UTF-8 text: byte 0xe9 at line 1, column 19"},
  };
  for (const auto& [path, message] : cases) {
    EXPECT_THAT([&] { Scenario::load(path); },
                ThrowsMessage<std::invalid_argument>(HasSubstr(path + ": " + message)));
  }
}

TEST_F(ScenarioFile, ADuplicateKeyIsRefusedNotSilentlyOverwritten) {
  std::string text = straight_doc().dump();
  text.insert(1, "\"version\": 1, ");  // the later "version" would win silently
  const std::string path = write("dup.json", text);
  EXPECT_THAT([&] { Scenario::load(path); },
              ThrowsMessage<std::invalid_argument>(
                  HasSubstr(path + ": duplicate key \"version\" in the top-level object")));
  EXPECT_THAT([&] { Scenario::from_json(text); },
              ThrowsMessage<std::invalid_argument>(
                  HasSubstr("Scenario::from_json(): duplicate key \"version\"")));
}

TEST_F(ScenarioFile, ParseErrorsNameTheFileAndTheField) {
  const std::string bad = write("bad.json", "{ not json");
  EXPECT_THAT([&] { Scenario::load(bad); }, ThrowsMessage<std::invalid_argument>(AllOf(
                                                HasSubstr(bad), HasSubstr("malformed JSON"))));
  json doc = straight_doc();
  doc["version"] = 3;
  const std::string v3 = write("v3.json", doc.dump());
  EXPECT_THAT([&] { Scenario::load(v3); },
              ThrowsMessage<std::invalid_argument>(
                  AllOf(HasSubstr(v3), HasSubstr("version must be in [1, 2], got 3"))));
}

TEST_F(ScenarioFile, Version2CarriesTheStartAccelerationAndSteering) {
  json doc = straight_doc();
  doc["version"] = 2;
  doc["ego"]["a"] = -1.25;
  doc["ego"]["steer"] = 0.05;
  const Scenario sc = Scenario::from_json(doc.dump());
  EXPECT_DOUBLE_EQ(sc.ego.a, -1.25);
  EXPECT_DOUBLE_EQ(sc.ego.steer, 0.05);
  const Scenario back = Scenario::from_json(sc.to_json());
  EXPECT_DOUBLE_EQ(back.ego.a, -1.25);
  EXPECT_DOUBLE_EQ(back.ego.steer, 0.05);
  // Version 1 starts with both at zero.
  json v1 = straight_doc();
  v1["version"] = 1;
  const Scenario old = Scenario::from_json(v1.dump());
  EXPECT_EQ(old.ego.a, 0.0);
  EXPECT_EQ(old.ego.steer, 0.0);
}

TEST_F(ScenarioFile, SavedTextLoadsBack) {
  const Scenario a = Scenario::load(test::data_path("curve.json"));
  const std::string path = write("copy.json", a.to_json());
  const Scenario b = Scenario::load(path);
  EXPECT_EQ(b.to_json(), a.to_json());
  EXPECT_NEAR(b.route().length(), a.route().length(), 1e-9);
}

}  // namespace
}  // namespace dse
