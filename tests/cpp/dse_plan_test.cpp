// End-to-end runs of the dse-plan executable on good and bad inputs.
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <vector>

#include "dse/features.hpp"
#include "test_scenarios.hpp"

namespace dse {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using ::testing::AllOf;
using ::testing::HasSubstr;
using ::testing::Not;
using ::testing::StartsWith;

using test::read_text;

class DsePlan : public ::testing::Test {
 protected:
  struct Result {
    int exit_code;
    std::string out, err;
  };

  void SetUp() override {
    dir_ = fs::path(::testing::TempDir()) /
           ("dse_plan_test_" +
            std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }

  std::string write(const std::string& name, const std::string& text) {
    const fs::path path = dir_ / name;
    std::ofstream(path) << text;
    return path.string();
  }

  // Runs dse-plan with `args` (already quoted where needed), capturing stdout and stderr.
  Result run(const std::string& args) {
    const fs::path out = dir_ / "stdout.txt", err = dir_ / "stderr.txt";
    const std::string cmd = std::string("'") + DSE_PLAN_EXE + "' " + args + " > '" + out.string() +
                            "' 2> '" + err.string() + "'";
    const int status = std::system(cmd.c_str());
    Result r{WIFEXITED(status) ? WEXITSTATUS(status) : -1, read_text(out), read_text(err)};
    return r;
  }

  // A short run of the straight scenario into dir_/out with extra arguments.
  Result run_straight(const std::string& extra = "") {
    return run("'" + test::data_path("straight.json") + "' --cycles 3 --policies 1024 --out '" +
               (dir_ / "out").string() + "' " + extra);
  }

  std::string scenario_with(const std::string& name, const std::function<void(json&)>& mutate) {
    json doc = json::parse(read_text(test::data_path("straight.json")));
    mutate(doc);
    return write(name, doc.dump());
  }

  fs::path dir_;
};

TEST_F(DsePlan, AGoodRunWritesTrajectorySummaryAndConfig) {
  const Result r = run_straight();
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const fs::path out = dir_ / "out";
  // trajectory.csv: a header and one row per cycle.
  std::ifstream csv(out / "trajectory.csv");
  std::string line;
  ASSERT_TRUE(std::getline(csv, line));
  EXPECT_THAT(line, StartsWith("cycle,t,x,y,yaw,v,a,steer,status,optimal_index,value"));
  int rows = 0;
  while (std::getline(csv, line)) {
    EXPECT_THAT(line, StartsWith(std::to_string(rows) + ","));
    EXPECT_THAT(line, HasSubstr(",ok,"));
    ++rows;
  }
  EXPECT_EQ(rows, 3);
  // summary.json, also printed on stdout.
  const json summary = json::parse(read_text(out / "summary.json"));
  EXPECT_EQ(summary.at("cycles"), 3);
  EXPECT_EQ(summary.at("cycles_ok"), 3);
  EXPECT_EQ(summary.at("fallback_brakes"), 0);
  EXPECT_NEAR(summary.at("route_length_m").get<double>(), 300.0, 1e-6);
  EXPECT_GT(summary.at("final_route_s_m").get<double>(), 6.0);
  EXPECT_EQ(json::parse(r.out), summary);
  // config.json: the full resolved configuration.
  const json config = json::parse(read_text(out / "config.json"));
  EXPECT_EQ(config.at("policies"), 1024);
  EXPECT_EQ(config.at("cycles"), 3);
  EXPECT_EQ(config.at("scenario_name"), "straight-two-lanes");
  ASSERT_EQ(config.at("theta").size(), static_cast<size_t>(kNumFeatures));
  const auto theta = default_theta();
  for (int i = 0; i < kNumFeatures; ++i) EXPECT_EQ(config.at("theta")[i].get<double>(), theta[i]);
  EXPECT_EQ(config.at("feature_names")[kCenterline], "centerline");
  EXPECT_THAT(r.err, HasSubstr("cycle 3/3"));  // progress on stderr
}

TEST_F(DsePlan, ThetaFilesAreListsOrNamedOverrides) {
  std::string list = "[";
  for (int i = 0; i < kNumFeatures; ++i) list += (i ? ", " : "") + std::to_string(i + 1);
  const Result a = run_straight("--theta '" + write("list.json", list + "]") + "'");
  ASSERT_EQ(a.exit_code, 0) << a.err;
  json config = json::parse(read_text(dir_ / "out" / "config.json"));
  for (int i = 0; i < kNumFeatures; ++i) EXPECT_EQ(config.at("theta")[i].get<double>(), i + 1.0);
  const Result b = run_straight("--theta '" + write("named.json", R"({"centerline": 7.5})") + "'");
  ASSERT_EQ(b.exit_code, 0) << b.err;
  config = json::parse(read_text(dir_ / "out" / "config.json"));
  EXPECT_EQ(config.at("theta")[kCenterline].get<double>(), 7.5);
  EXPECT_EQ(config.at("theta")[kDirection].get<double>(), default_theta()[kDirection]);
}

TEST_F(DsePlan, BadScenariosFailWithAClearMessage) {
  struct Case {
    std::string path, message;
  };
  const std::vector<Case> cases = {
      {(dir_ / "missing.json").string(), "cannot read the file"},
      {dir_.string(), "is a directory, not a file"},
      {write("empty.json", ""), "is empty (0 bytes)"},
      {write("dup.json",
             "{\"version\": 1, " + read_text(test::data_path("straight.json")).substr(1)),
       "duplicate key \"version\" in the top-level object"},
      {write("malformed.json", "{\"format\": \"dse-scenario\", \"version\": "), "malformed JSON"},
      {scenario_with("v3.json", [](json& d) { d["version"] = 3; }),
       "scenario.version must be in [1, 2], got 3"},
      {scenario_with("width.json", [](json& d) { d["lanes"][0]["width_m"] = -3.5; }),
       "lanes[0].width_m must be positive, got -3.5"},
  };
  for (const Case& c : cases) {
    const Result r =
        run("'" + c.path + "' --cycles 1 --policies 16 --out '" + (dir_ / "out").string() + "'");
    EXPECT_NE(r.exit_code, 0) << c.message;
    EXPECT_THAT(r.err,
                AllOf(HasSubstr("dse-plan: error:"), HasSubstr(c.path), HasSubstr(c.message)));
    EXPECT_FALSE(fs::exists(dir_ / "out" / "summary.json"));
  }
}

TEST_F(DsePlan, BadThetaFilesFailWithAClearMessage) {
  std::string fourteen = "[1";
  for (int i = 1; i < 14; ++i) fourteen += ", 1";
  fourteen += "]";
  struct Case {
    std::string text, message;
  };
  const std::vector<Case> cases = {
      // NaN is no JSON number: the file is refused as malformed.
      {R"({"theta": [NaN, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1]})", "malformed JSON"},
      {R"({"lon_velocity": NaN})", "malformed JSON"},
      {fourteen, "theta must have 15 entries, got 14"},
      {R"({"lon_velocity": -1})", "theta[2] (lon_velocity) must be finite and >= 0, got -1"},
      {R"({"lon_velocity": 1e308})", "theta[2] (lon_velocity) must be <= 1e+20"},
      {R"({"speed": 1})", "unknown feature \"speed\""},
      {R"({"centerline": "high"})", "centerline must be a number"},
      {"42", "expected a list of 15 weights"},
  };
  for (const Case& c : cases) {
    const std::string theta = write("theta.json", c.text);
    const Result r = run_straight("--theta '" + theta + "'");
    EXPECT_NE(r.exit_code, 0) << c.text;
    EXPECT_THAT(r.err, AllOf(HasSubstr("dse-plan: error: --theta"), HasSubstr(c.message)))
        << c.text;
  }
  const Result missing = run_straight("--theta '" + (dir_ / "nope.json").string() + "'");
  EXPECT_NE(missing.exit_code, 0);
  EXPECT_THAT(missing.err, HasSubstr("--theta " + (dir_ / "nope.json").string() + ": cannot read"));
  const Result folder = run_straight("--theta '" + dir_.string() + "'");
  EXPECT_NE(folder.exit_code, 0);
  EXPECT_THAT(folder.err, HasSubstr("--theta " + dir_.string() + ": is a directory, not a file"));
}

// DISABLED: a theta file with a number out of double range (1e999) fails, but with nlohmann's
// "dse-plan: error: [json.exception.out_of_range.406] number overflow parsing '1e999'", which names
// neither --theta nor the file: load_theta() in cpp/apps/dse_plan.cpp catches only
// json::parse_error; it should catch json::exception (406 is an out_of_range exception).
TEST_F(DsePlan, AnOverflowingThetaNamesTheOptionAndTheFile) {
  const std::string theta = write("theta.json", R"({"lon_velocity": 1e999})");
  const Result r = run_straight("--theta '" + theta + "'");
  EXPECT_NE(r.exit_code, 0);
  EXPECT_THAT(r.err, AllOf(HasSubstr("dse-plan: error: --theta"), HasSubstr(theta)));
}

// A drive's columns without its timing ones (trajectory.csv's *_ms and map columns vary by run).
// One JSON document per line of `text` (the replies of dse-plan --serve).
std::vector<json> json_lines(const std::string& text) {
  std::vector<json> out;
  std::stringstream lines(text);
  for (std::string line; std::getline(lines, line);) out.push_back(json::parse(line));
  return out;
}

std::vector<std::string> drive_columns(const fs::path& csv_path) {
  std::ifstream csv(csv_path);
  std::string line;
  std::getline(csv, line);
  std::vector<std::string> names;
  std::stringstream header(line);
  for (std::string name; std::getline(header, name, ',');) names.push_back(name);
  std::vector<std::string> kept;
  while (std::getline(csv, line)) {
    std::stringstream row(line);
    std::string cell, out;
    for (size_t i = 0; std::getline(row, cell, ','); ++i) {
      const std::string& name = i < names.size() ? names[i] : std::string();
      if (name.size() > 3 && name.compare(name.size() - 3, 3, "_ms") == 0) continue;
      if (name.rfind("map_", 0) == 0) continue;
      out += cell + ",";
    }
    kept.push_back(out);
  }
  return kept;
}

TEST_F(DsePlan, EveryRolloutKernelDrivesTheSameDriveAndTheConfigNamesIt) {
  // Ten cycles at 1,024 policies: the drive moves and plans from states off the lane centre.
  auto drive = [&](const std::string& extra) {
    return run("'" + test::data_path("straight.json") + "' --cycles 10 --policies 1024 --out '" +
               (dir_ / "out").string() + "' " + extra);
  };
  const Result ref = drive("--rollout scalar");
  ASSERT_EQ(ref.exit_code, 0) << ref.err;
  EXPECT_EQ(json::parse(read_text(dir_ / "out" / "config.json")).at("rollout_kernel"), "scalar");
  const auto scalar = drive_columns(dir_ / "out" / "trajectory.csv");
  ASSERT_EQ(scalar.size(), 10u);
  const Result r = drive("");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const std::string kernel =
      json::parse(read_text(dir_ / "out" / "config.json")).at("rollout_kernel");
  EXPECT_TRUE(kernel == "sse2" || kernel == "avx2") << kernel;
  EXPECT_EQ(drive_columns(dir_ / "out" / "trajectory.csv"), scalar);
  const Result bad = run_straight("--rollout avx512");
  EXPECT_NE(bad.exit_code, 0);
  EXPECT_THAT(bad.err, HasSubstr("--rollout"));
}

TEST_F(DsePlan, BadOptionsFail) {
  const Result policies =
      run("'" + test::data_path("straight.json") + "' --cycles 1 --policies 100 --out '" +
          (dir_ / "out").string() + "'");
  EXPECT_NE(policies.exit_code, 0);
  EXPECT_THAT(policies.err, HasSubstr("policies must be a power of two"));
  const Result dt = run_straight("--dt 0");
  EXPECT_NE(dt.exit_code, 0);
  EXPECT_THAT(dt.err, HasSubstr("dt_s must be positive, got 0"));
  // Option limits read as such (not "not in range 0 to 1.797e308").
  const Result cycles = run_straight("--cycles 0");
  EXPECT_NE(cycles.exit_code, 0);
  EXPECT_THAT(cycles.err, HasSubstr("--cycles: Value 0 not in range 1 to 100000"));
  EXPECT_THAT(cycles.err, Not(HasSubstr("1797693")));
  // A horizon whose tree could not be allocated is refused by its limit, not by std::bad_alloc.
  const Result horizon = run_straight("--horizon 1e6");
  EXPECT_NE(horizon.exit_code, 0);
  EXPECT_THAT(horizon.err,
              HasSubstr("horizon_s / dt_s must give at most 1000 steps, got 10000000"));
  const Result threads = run_straight("--threads 0");
  EXPECT_NE(threads.exit_code, 0);
  EXPECT_THAT(threads.err, HasSubstr("threads"));
  const Result no_scenario = run("--cycles 1");
  EXPECT_NE(no_scenario.exit_code, 0);
  EXPECT_THAT(no_scenario.err, HasSubstr("scenario"));
}

std::string test_encoder(const std::string& name) {
  return std::string(DSE_TEST_ENCODER_DIR) + "/" + name + ".pt";
}

class DsePlanEncoder : public DsePlan, public ::testing::WithParamInterface<std::string> {};

// The same network in both runtimes: TorchScript (good.pt) and AOTInductor (good.pt2).
INSTANTIATE_TEST_SUITE_P(Runtimes, DsePlanEncoder, ::testing::Values("torchscript", "aoti"));

TEST_P(DsePlanEncoder, ALearnedEncoderDrivesAndLogsItsWeightsAndTiming) {
  if (!DSE_WITH_TORCH_BUILD) GTEST_SKIP() << "this build has no libtorch";
  const std::string model =
      GetParam() == "aoti" ? std::string(DSE_TEST_ENCODER_DIR) + "/good.pt2" : test_encoder("good");
  const Result r = run_straight("--reward '" + model + "'");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const fs::path out = dir_ / "out";
  std::ifstream csv(out / "trajectory.csv");
  std::string header, row;
  ASSERT_TRUE(std::getline(csv, header));
  EXPECT_THAT(header, HasSubstr(",situation,reward_status,inference_ms,theta_lon_acceleration,"));
  EXPECT_THAT(header, HasSubstr(",theta_min_progress"));
  int rows = 0;
  while (std::getline(csv, row)) {
    EXPECT_THAT(row, HasSubstr(",ok,"));
    ++rows;
  }
  EXPECT_EQ(rows, 3);
  const json summary = json::parse(read_text(out / "summary.json"));
  EXPECT_EQ(summary.at("reward_model"), "encoder");
  EXPECT_EQ(summary.at("reward_failures"), 0);
  EXPECT_EQ(summary.at("reward_inferences"), 3);  // the bootstrap of cycle 0, then cycles 1, 2
  EXPECT_GT(summary.at("inference_ms_median").get<double>(), 0.0);
  // The test encoder was trained on "straight" at 64 policies: both are reported, not fatal.
  EXPECT_THAT(summary.at("warnings").dump(), HasSubstr("not trained on scenario"));
  EXPECT_THAT(r.err, HasSubstr("warning: the model was trained on policy sets of 64"));
  const json config = json::parse(read_text(out / "config.json"));
  EXPECT_EQ(config.at("reward").at("run_id"), "test-encoder");
  EXPECT_EQ(config.at("reward").at("runtime"), GetParam());
  EXPECT_EQ(config.at("reward").at("history"), 2);
}

TEST_P(DsePlanEncoder, ServeDrivesEachRequestAsItsOwnCallWouldAndAnswersEveryLine) {
  if (!DSE_WITH_TORCH_BUILD) GTEST_SKIP() << "this build has no libtorch";
  const std::string model =
      GetParam() == "aoti" ? std::string(DSE_TEST_ENCODER_DIR) + "/good.pt2" : test_encoder("good");
  const Result alone = run_straight("--reward '" + model + "'");
  ASSERT_EQ(alone.exit_code, 0) << alone.err;
  const auto reference = drive_columns(dir_ / "out" / "trajectory.csv");
  ASSERT_EQ(reference.size(), 3u);
  auto request = [&](const std::string& out, const std::string& scenario) {
    return json({scenario, "--cycles", "3", "--policies", "1024", "--out", (dir_ / out).string(),
                 "--reward", model})
        .dump();
  };
  const std::string requests =
      write("requests.jsonl", request("a", test::data_path("straight.json")) + "\n" +
                                  request("b", (dir_ / "missing.json").string()) + "\n" +
                                  "not json\n" + R"(["--cycles", "0"])" + "\n" +
                                  request("c", test::data_path("straight.json")) + "\n");
  const Result r = run("--serve < '" + requests + "'");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const std::vector<json> replies = json_lines(r.out);
  ASSERT_EQ(replies.size(), 5u) << r.out;
  EXPECT_EQ(replies[0], json({{"ok", true}}));
  EXPECT_EQ(replies[1].at("ok"), false);
  EXPECT_THAT(replies[1].at("error").get<std::string>(), HasSubstr("missing.json"));
  EXPECT_EQ(replies[2].at("ok"), false);  // not JSON: answered, and the server goes on
  EXPECT_EQ(replies[3].at("ok"), false);
  EXPECT_THAT(replies[3].at("error").get<std::string>(),
              HasSubstr("--cycles: Value 0 not in range 1 to 100000"));
  EXPECT_EQ(replies[4], json({{"ok", true}}));
  // Each drive is the drive of a call of its own (the model loaded again: no state carried).
  EXPECT_EQ(drive_columns(dir_ / "a" / "trajectory.csv"), reference);
  EXPECT_EQ(drive_columns(dir_ / "c" / "trajectory.csv"), reference);
  EXPECT_EQ(json::parse(read_text(dir_ / "c" / "summary.json")).at("reward_inferences"), 3);
  EXPECT_THAT(r.err, Not(HasSubstr("dse-plan: cycle")));  // no progress lines in serve mode
}

TEST_F(DsePlan, ServeAnswersARequestThatIsNotUtf8AndGoesOn) {
  // The parser's message quotes the bad bytes: the reply replaces them instead of failing to
  // encode (which would end the server for every drive after it).
  const std::string good = json({test::data_path("straight.json"), "--cycles", "2", "--policies",
                                 "64", "--out", (dir_ / "a").string()})
                               .dump();
  const std::string requests = write("requests.jsonl", "[\"\xff\xfe\"]\n" + good + "\n");
  const Result r = run("--serve < '" + requests + "'");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const std::vector<json> replies = json_lines(r.out);
  ASSERT_EQ(replies.size(), 2u) << r.out;
  EXPECT_EQ(replies[0].at("ok"), false);
  EXPECT_THAT(replies[0].at("error").get<std::string>(), HasSubstr("UTF-8"));
  EXPECT_EQ(replies[1], json({{"ok", true}}));
}

TEST_F(DsePlan, BadRewardModelsFailAtLoadWithAClearMessage) {
  std::vector<std::pair<std::string, std::string>> cases = {
      {(dir_ / "missing.pt").string(), "cannot read the file"},
      {write("junk.json", "not json"), "malformed JSON"},
      {write("negative.json", R"({"kind": "dse-reward-model", "schema_version": 1,
          "model": "linear", "method": "piirl", "run_id": "r", "feature_names": )" +
                                  json(feature_names()).dump() +
                                  R"(, "theta": [1, 1, 1, -2, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1]})"),
       "theta[3] (lat_acceleration) must be finite and >= 0, got -2"},
  };
  std::string random(256, '\0');
  for (size_t i = 0; i < random.size(); ++i) random[i] = static_cast<char>((i * 151 + 7) % 256);
  cases.push_back(
      {write("random.bin", random),
       "neither a JSON reward model (not UTF-8 text: byte 0x9e at line 1, column 2) nor "
       "a TorchScript archive"});
  cases.push_back({dir_.string(), "is a directory, not a file"});
  cases.push_back({write("empty.pt", ""), "is empty (0 bytes)"});
  if (DSE_WITH_TORCH_BUILD) {
    // Sizes the encoder's buffers are made from: a limit, not std::bad_alloc.
    cases.push_back({test_encoder("huge_history"),
                     "encoder.history must be an integer >= 1 and <= 1000, got 2000000000"});
    cases.push_back({test_encoder("huge_subset"),
                     "encoder.subset must be an integer >= 1 and <= 4194304, got 2000000000"});
    cases.push_back({test_encoder("truncated"), "is damaged: truncated"});
    cases.push_back({test_encoder("bitflip"), "does not match its CRC-32"});
    const std::string packages = DSE_TEST_ENCODER_DIR;
    cases.push_back({packages + "/bitflip.pt2", "does not match its CRC-32"});
    cases.push_back({packages + "/foreign_isa.pt2", "compiled for the instruction set \"NEON\""});
    cases.push_back({test_encoder("wrong_shape"), "encoder output has 14 values"});
  }
  for (const auto& [path, message] : cases) {
    const Result r = run_straight("--reward '" + path + "'");
    EXPECT_EQ(r.exit_code, 2) << path;
    EXPECT_THAT(r.err,
                AllOf(HasSubstr("dse-plan: error: reward model " + path), HasSubstr(message)));
  }
}

}  // namespace
}  // namespace dse
