// Reward models: JSON loading and its errors, the PILIRL online rule, the encoder's subset and
// history, OnlineReward's fallback, the closed loop with a learned reward, and the TorchScript
// runtime on real archives (good and deliberately broken, tests/cpp/make_test_encoders.py).
#include "dse/reward_model.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <nlohmann/json.hpp>

#include "alloc_counter.hpp"
#include "dse/closed_loop.hpp"
#include "dse/reward_loader.hpp"
#include "test_scenarios.hpp"

namespace dse {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using ::testing::AllOf;
using ::testing::HasSubstr;
using ::testing::ThrowsMessage;

constexpr bool kWithTorch = DSE_WITH_TORCH_BUILD;

json meta(const std::string& model) {
  return {{"kind", "dse-reward-model"},
          {"schema_version", 1},
          {"model", model},
          {"method", model == "linear" ? "piirl" : "pilirl"},
          {"run_id", "test"},
          {"feature_names", feature_names()},
          {"trained_on", {{"scenarios", {"straight-two-lanes"}}, {"policies", 512}}}};
}

std::vector<double> weights(double base) {
  std::vector<double> w(kNumFeatures);
  for (int i = 0; i < kNumFeatures; ++i) w[i] = base + 0.1 * i;
  return w;
}

std::string write_json(const std::string& name, const json& doc) {
  const fs::path path = fs::path(::testing::TempDir()) / ("reward_model_test_" + name);
  std::ofstream(path) << doc.dump();
  return path.string();
}

std::string encoder(const std::string& name, const std::string& suffix = ".pt") {
  return std::string(DSE_TEST_ENCODER_DIR) + "/" + name + suffix;
}

// A policy set of P policies with feature f(p, j) = p + j / 10 and action a(p, j) = p * 10 + j.
PolicySet make_set(int p_count) {
  PolicySet set;
  set.features.resize(p_count, kNumFeatures);
  set.actions.resize(p_count, kNumActions);
  for (int p = 0; p < p_count; ++p) {
    for (int j = 0; j < kNumFeatures; ++j) set.features(p, j) = p + j / 10.0f;
    for (int j = 0; j < kNumActions; ++j) set.actions(p, j) = p * 10.0f + j;
  }
  set.valid.assign(p_count, 1);
  set.num_valid = p_count;
  set.optimal_index = 0;
  set.status = PlanStatus::kOk;
  return set;
}

Eigen::VectorXd vec(const std::vector<double>& v) {
  return Eigen::Map<const Eigen::VectorXd>(v.data(), static_cast<Eigen::Index>(v.size()));
}

// --- JSON models ---

TEST(RewardJson, ALinearModelGivesItsThetaEveryCycle) {
  json doc = meta("linear");
  doc["theta"] = weights(1.0);
  auto model = load_reward_model(write_json("linear.json", doc));
  EXPECT_EQ(model->info().model, "linear");
  EXPECT_EQ(model->info().method, "piirl");
  EXPECT_EQ(model->info().trained_policies, 512);
  ASSERT_EQ(model->info().trained_scenarios.size(), 1u);
  Eigen::VectorXd theta(kNumFeatures);
  model->initial_theta({}, theta);
  EXPECT_TRUE(theta.isApprox(vec(weights(1.0))));
  model->infer(make_set(4), {}, theta);
  EXPECT_TRUE(theta.isApprox(vec(weights(1.0))));
}

TEST(RewardJson, TheSituationModelFollowsTheLabel) {
  json doc = meta("situation");
  for (int s = 1; s <= 4; ++s) doc["theta_by_situation"][std::to_string(s)] = weights(s);
  auto model = load_reward_model(write_json("situation.json", doc));
  Eigen::VectorXd theta(kNumFeatures);
  for (int s = 1; s <= 4; ++s) {
    model->infer(make_set(2), RewardContext{s}, theta);
    EXPECT_DOUBLE_EQ(theta[0], s);
  }
  model->initial_theta(RewardContext{9}, theta);  // an unknown label: situation 1
  EXPECT_DOUBLE_EQ(theta[0], 1.0);
  Scenario sc;
  sc.segments = {{1, 0.0, 50.0, 2}, {2, 50.0, 90.0, 3}};
  EXPECT_EQ(situation_at(sc.segments, 10.0), 2);
  EXPECT_EQ(situation_at(sc.segments, 50.0), 3);
  EXPECT_EQ(situation_at(sc.segments, 95.0), 0);  // outside every segment
}

TEST(RewardJson, BadFilesNameTheFileAndTheProblem) {
  struct Case {
    std::string name;
    std::function<void(json&)> mutate;
    std::string message;
  };
  const std::vector<Case> cases = {
      {"kind", [](json& d) { d["kind"] = "dse-model"; }, "not a dse reward model"},
      {"version", [](json& d) { d["schema_version"] = 2; }, "schema_version 2 is not supported"},
      {"model", [](json& d) { d["model"] = "tree"; }, "model must be one of"},
      {"names", [](json& d) { std::swap(d["feature_names"][0], d["feature_names"][1]); },
       "do not match this planner's 15 features"},
      {"negative", [](json& d) { d["theta"][3] = -1.0; },
       "theta[3] (lat_acceleration) must be finite and >= 0, got -1"},
      {"short", [](json& d) { d["theta"].erase(0); }, "theta must be a list of 15 weights, got 14"},
      // Finite as a double, not as a float: refused (no NaN / -inf rewards with status ok).
      {"above_float", [](json& d) { d["theta"][4] = 1e39; },
       "theta[4] (lat_jerk) must be <= 1e+20 (rewards are summed in float arithmetic), got 1e+39"},
      {"no_theta", [](json& d) { d.erase("theta"); }, "missing field \"theta\""},
      {"encoder_json", [](json& d) { d["model"] = "encoder"; }, "missing field \"encoder\""},
  };
  for (const Case& c : cases) {
    json doc = meta("linear");
    doc["theta"] = weights(1.0);
    c.mutate(doc);
    const std::string path = write_json(c.name + ".json", doc);
    EXPECT_THAT([&] { load_reward_model(path); },
                ThrowsMessage<std::invalid_argument>(AllOf(HasSubstr(path), HasSubstr(c.message))))
        << c.name;
  }
  json mix = meta("mixture");
  mix["theta_c"] = {weights(1.0), weights(2.0)};
  mix["psi"] = {1.0};
  const std::string path = write_json("psi.json", mix);
  EXPECT_THAT(
      [&] { load_reward_model(path); },
      ThrowsMessage<std::invalid_argument>(HasSubstr("psi must have one prior per cluster")));
  const std::string missing = (fs::path(::testing::TempDir()) / "no_such_model.json").string();
  EXPECT_THAT(
      [&] { load_reward_model(missing); },
      ThrowsMessage<std::invalid_argument>(AllOf(HasSubstr(missing), HasSubstr("cannot read"))));
  const fs::path malformed = fs::path(::testing::TempDir()) / "reward_model_test_malformed.json";
  std::ofstream(malformed) << "{\"kind\": \"dse-reward-model\", ";
  EXPECT_THAT([&] { load_reward_model(malformed.string()); },
              ThrowsMessage<std::invalid_argument>(HasSubstr("malformed JSON")));
}

// --- the PILIRL mixture ---

TEST(MixtureReward, BetaIsThePosteriorOfThePreviousOptimalPolicy) {
  // Two clusters on a 3-policy set; cluster 0 likes policy 0, cluster 1 policy 2.
  RowMatrixXd theta_c = RowMatrixXd::Zero(2, kNumFeatures);
  theta_c(0, 0) = 2.0;
  theta_c(1, 1) = 2.0;
  Eigen::VectorXd psi(2);
  psi << 0.3, 0.7;
  MixtureReward model(theta_c, psi);
  PolicySet set = make_set(3);
  set.features.setZero();
  set.features(0, 1) = 1.0f;  // policy 0 costs cluster 1
  set.features(2, 0) = 1.5f;  // policy 2 costs cluster 0
  set.features(1, 0) = 0.5f;
  set.features(1, 1) = 0.5f;
  Eigen::VectorXd theta(kNumFeatures);
  model.initial_theta({}, theta);
  EXPECT_TRUE(theta.isApprox(theta_c.transpose() * psi));
  for (int opt : {0, 2}) {
    set.optimal_index = opt;
    model.infer(set, {}, theta);
    Eigen::VectorXd expected(2);
    for (int c = 0; c < 2; ++c) {
      double z = 0.0;
      for (int p = 0; p < 3; ++p)
        z += std::exp(-theta_c.row(c).dot(set.features.row(p).cast<double>()));
      expected[c] =
          psi[c] * std::exp(-theta_c.row(c).dot(set.features.row(opt).cast<double>())) / z;
    }
    expected /= expected.sum();
    EXPECT_NEAR(model.beta()[0], expected[0], 1e-12) << "optimal policy " << opt;
    EXPECT_TRUE(theta.isApprox(theta_c.transpose() * expected, 1e-12));
  }
  EXPECT_GT(model.beta()[1], 0.7) << "policy 2 is cluster 1's choice";
  // Invalid policies are outside the softmax; no valid policy: back to the priors.
  set.valid = {1, 0, 1};
  set.num_valid = 2;
  model.infer(set, {}, theta);
  const double z0 = 1.0 + std::exp(-3.0), z1 = std::exp(-2.0) + 1.0;
  const double b0 = 0.3 * std::exp(-3.0) / z0, b1 = 0.7 / z1;
  EXPECT_NEAR(model.beta()[0], b0 / (b0 + b1), 1e-12);
  set.valid = {0, 0, 0};
  set.num_valid = 0;
  model.infer(set, {}, theta);
  EXPECT_TRUE(model.beta().isApprox(psi));
}

TEST(MixtureReward, TheSituationRuleTakesThePriorOfTheNextLabel) {
  json doc = meta("mixture");
  doc["theta_c"] = {weights(1.0), weights(3.0)};
  doc["psi"] = {0.5, 0.5};
  doc["online_rule"] = "situation";
  doc["psi_by_situation"] = {
      {"1", {1.0, 0.0}}, {"2", {0.0, 2.0}}, {"3", {1.0, 3.0}}, {"4", {0.5, 0.5}}};
  auto model = load_reward_model(write_json("mixture_situation.json", doc));
  Eigen::VectorXd theta(kNumFeatures);
  model->initial_theta(RewardContext{2}, theta);
  EXPECT_DOUBLE_EQ(theta[0], 3.0);  // cluster 1 alone
  const PolicySet set = make_set(3);
  const double want[5] = {2.0, 1.0, 3.0, 2.5, 2.0};  // label 0 (none): psi
  for (int s = 0; s <= 4; ++s) {
    model->infer(set, RewardContext{s}, theta);
    EXPECT_DOUBLE_EQ(theta[0], want[s]) << "label " << s;
  }
  // Allocation-free like every model; the set is not read.
  PolicySet empty;
  EXPECT_EQ(test::allocations_of([&] { model->infer(empty, RewardContext{3}, theta); }), 0);
  // Bad tables are named.
  const std::vector<std::pair<std::function<void(json&)>, std::string>> bad = {
      {[](json& d) { d["online_rule"] = "sticky"; }, "online_rule must be"},
      {[](json& d) { d.erase("psi_by_situation"); }, "missing field \"psi_by_situation\""},
      {[](json& d) { d["psi_by_situation"].erase("3"); }, "has no situation \"3\""},
      {[](json& d) { d["psi_by_situation"]["2"] = {1.0}; }, "psi_by_situation.2 must have one"},
      {[](json& d) {
         d["psi_by_situation"]["4"] = {-1.0, 1.0};
       },
       "psi_by_situation.4[0] must be a finite number >= 0"},
      {[](json& d) {
         d["psi_by_situation"]["1"] = {0.0, 0.0};
       },
       "must not be all zero"},
  };
  for (size_t i = 0; i < bad.size(); ++i) {
    json d = doc;
    bad[i].first(d);
    const std::string path = write_json("mixture_bad_" + std::to_string(i) + ".json", d);
    EXPECT_THAT([&] { load_reward_model(path); }, ThrowsMessage<std::invalid_argument>(AllOf(
                                                      HasSubstr(path), HasSubstr(bad[i].second))));
  }
}

// --- the encoder over a fake runtime ---

class FakeRuntime : public EncoderRuntime {
 public:
  std::function<void(const float*, const float*, const uint8_t*, int, std::vector<float>&)> fn;
  std::string name() const override { return "fake"; }
  void run(const float* f, const float* a, const uint8_t* v, int k,
           std::vector<float>& out) override {
    fn(f, a, v, k, out);
  }
};

RewardModelInfo encoder_info(int subset, int history) {
  RewardModelInfo info;
  info.model = "encoder";
  info.subset = subset;
  info.history = history;
  return info;
}

Eigen::VectorXd fallback_theta() { return Eigen::VectorXd::Constant(kNumFeatures, 0.25); }

TEST(EncoderReward, GathersEveryStrideThPolicyZeroingInvalidOnes) {
  auto runtime = std::make_unique<FakeRuntime>();
  std::vector<float> seen_f, seen_a;
  std::vector<uint8_t> seen_v;
  runtime->fn = [&](const float* f, const float* a, const uint8_t* v, int k,
                    std::vector<float>& out) {
    seen_f.assign(f, f + k * kNumFeatures);
    seen_a.assign(a, a + k * kNumActions);
    seen_v.assign(v, v + k);
    out.assign(kNumFeatures, 1.0f);
  };
  EncoderReward model(std::move(runtime), fallback_theta(), encoder_info(4, 1));
  PolicySet set = make_set(16);
  set.valid[8] = 0;  // the third subset member
  set.features(8, 0) = std::numeric_limits<float>::quiet_NaN();
  Eigen::VectorXd theta(kNumFeatures);
  model.infer(set, {}, theta);
  ASSERT_EQ(seen_v.size(), 4u);
  EXPECT_EQ(seen_v, (std::vector<uint8_t>{1, 1, 0, 1}));
  for (int i = 0; i < 4; ++i) {
    const int p = 4 * i;  // stride P / K = 4
    const float expect_f = i == 2 ? 0.0f : p + 0.3f;
    EXPECT_FLOAT_EQ(seen_f[i * kNumFeatures + 3], expect_f) << i;
    EXPECT_FLOAT_EQ(seen_a[i * kNumActions + 1], i == 2 ? 0.0f : p * 10.0f + 1) << i;
  }
  EXPECT_NO_THROW(model.check_planner(16));
  EXPECT_THAT([&] { model.check_planner(18); },
              ThrowsMessage<std::invalid_argument>(HasSubstr("not a multiple of K")));
  EXPECT_THAT([&] { model.infer(make_set(6), {}, theta); },
              ThrowsMessage<std::invalid_argument>(HasSubstr("not a multiple of K = 4")));
}

TEST(OnlineReward, TheEncoderMeanOfTheLastHGoodPredictionsSurvivesFailures) {
  auto runtime = std::make_unique<FakeRuntime>();
  int call = 0;
  // Predictions 1, 2, 3, then failures of every kind, then 10.
  runtime->fn = [&](const float*, const float*, const uint8_t*, int, std::vector<float>& out) {
    ++call;
    out.assign(kNumFeatures, static_cast<float>(call));
    if (call == 4) throw std::runtime_error("boom");
    if (call == 5) out[2] = std::numeric_limits<float>::quiet_NaN();
    if (call == 6) out[2] = -1.0f;
    if (call == 7) out.resize(14);
    if (call == 8) out[0] = std::numeric_limits<float>::infinity();
    if (call == 9) out[0] = 1e30f;  // finite as a float, above kThetaMax
    if (call == 10) out.assign(kNumFeatures, 10.0f);
  };
  OnlineReward reward(
      std::make_unique<EncoderReward>(std::move(runtime), fallback_theta(), encoder_info(2, 2)),
      fallback_theta());
  EXPECT_TRUE(reward.start({}).isApprox(fallback_theta()));
  EXPECT_TRUE(reward.model().bootstraps());
  const PolicySet set = make_set(4);
  const std::vector<double> expected = {1.0, 1.5, 2.5, 2.5, 2.5, 2.5, 2.5, 2.5, 2.5, 6.5};
  const std::vector<std::string> errors = {"",
                                           "",
                                           "",
                                           "boom",
                                           "theta[2] (lon_velocity) = nan",
                                           "= -1",
                                           "has 14 values",
                                           "= inf",
                                           "= 1e+30 is not finite and in [0, 1e+20]",
                                           ""};
  for (size_t k = 0; k < expected.size(); ++k) {
    const Eigen::VectorXd& theta = reward.next(set, {});
    EXPECT_DOUBLE_EQ(theta[0], expected[k]) << "call " << k + 1;
    const bool failed = !errors[k].empty();
    EXPECT_EQ(reward.status(), failed ? RewardStatus::kFallback : RewardStatus::kOk) << k + 1;
    if (failed) EXPECT_THAT(reward.last_error(), HasSubstr(errors[k])) << k + 1;
    EXPECT_GE(reward.inference_ms(), 0.0);
  }
  EXPECT_EQ(reward.failures(), 6);
  EXPECT_EQ(reward.inferences(), 10);
}

TEST(OnlineReward, AFailureBeforeAnyGoodThetaUsesTheConfiguredFallback) {
  auto runtime = std::make_unique<FakeRuntime>();
  runtime->fn = [](const float*, const float*, const uint8_t*, int, std::vector<float>&) {
    throw std::runtime_error("no network");
  };
  Eigen::VectorXd fallback = Eigen::VectorXd::Constant(kNumFeatures, 3.0);
  OnlineReward reward(
      std::make_unique<EncoderReward>(std::move(runtime), fallback, encoder_info(2, 1)), fallback);
  reward.start({});
  EXPECT_TRUE(reward.next(make_set(2), {}).isApprox(fallback));
  EXPECT_EQ(reward.status(), RewardStatus::kFallback);
  EXPECT_THAT(reward.last_error(), HasSubstr("no network"));
}

TEST(OnlineReward, InferenceAllocatesNothingPerCycleOutsideTheNetworkRuntime) {
  json doc = meta("linear");
  RowMatrixXd theta_c(3, kNumFeatures);
  for (int c = 0; c < 3; ++c) theta_c.row(c) = vec(weights(c + 1.0)).transpose();
  std::vector<std::unique_ptr<RewardModel>> models;
  models.push_back(std::make_unique<LinearReward>(vec(weights(1.0))));
  models.push_back(std::make_unique<SituationReward>(RowMatrixXd::Ones(4, kNumFeatures)));
  models.push_back(std::make_unique<MixtureReward>(theta_c, Eigen::Vector3d(0.2, 0.3, 0.5)));
  auto runtime = std::make_unique<FakeRuntime>();
  runtime->fn = [](const float*, const float*, const uint8_t*, int, std::vector<float>& out) {
    out.assign(kNumFeatures, 2.0f);  // within the reserved capacity
  };
  models.push_back(
      std::make_unique<EncoderReward>(std::move(runtime), fallback_theta(), encoder_info(16, 3)));
  const PolicySet set = make_set(256);
  for (auto& model : models) {
    const std::string name = model->info().model;
    OnlineReward reward(std::move(model), fallback_theta());
    reward.start({});
    reward.next(set, {});  // warm-up
    const long n = test::allocations_of([&] {
      for (int k = 0; k < 5; ++k) reward.next(set, RewardContext{k % 4 + 1});
    });
    EXPECT_EQ(n, 0) << name;
    EXPECT_EQ(reward.failures(), 0) << name << ": " << reward.last_error();
  }
}

// --- replay of recorded cycles ---

TEST(ReplayOnline, TheEncoderBootstrapsAndEachCyclePicksThePlannersOptimalPolicy) {
  auto runtime = std::make_unique<FakeRuntime>();
  float call = 0.0f;  // the k-th inference predicts k everywhere
  runtime->fn = [&](const float*, const float*, const uint8_t*, int, std::vector<float>& out) {
    out.assign(kNumFeatures, ++call);
  };
  OnlineReward reward(
      std::make_unique<EncoderReward>(std::move(runtime), fallback_theta(), encoder_info(2, 2)),
      fallback_theta());
  const int n = 4, p_count = 4;
  RowMatrixXf features(n * p_count, kNumFeatures), actions(n * p_count, kNumActions);
  const PolicySet set = make_set(p_count);  // -theta . f is largest at policy 0
  for (int k = 0; k < n; ++k) {
    features.middleRows(k * p_count, p_count) = set.features;
    actions.middleRows(k * p_count, p_count) = set.actions;
  }
  using Mask = Eigen::Matrix<uint8_t, Eigen::Dynamic, 1>;
  Mask valid = Mask::Ones(n * p_count);
  valid[2 * p_count] = 0;                         // cycle 2 without policy 0
  valid.segment(3 * p_count, p_count).setZero();  // cycle 3 without any
  const Eigen::VectorXi situation = Eigen::VectorXi::Constant(n, 2);
  const OnlineReplay out = replay_online(reward, p_count, features, actions, valid, situation);
  // theta_0 = p_0 (the bootstrap), theta_1 = theta_0, then the mean of the last two predictions.
  const std::vector<double> expected = {1.0, 1.0, 1.5, 2.5};
  for (int k = 0; k < n; ++k) {
    EXPECT_DOUBLE_EQ(out.theta(k, 3), expected[k]) << k;
    EXPECT_EQ(out.status[k], RewardStatus::kOk) << k;
  }
  EXPECT_EQ(out.optimal_index, (std::vector<int>{0, 0, 1, -1}));
  EXPECT_EQ(reward.inferences(), 3);  // the bootstrap, then after cycles 1 and 2

  EXPECT_THAT(
      [&] { replay_online(reward, p_count, features.topRows(15), actions, valid, situation); },
      ThrowsMessage<std::invalid_argument>(
          HasSubstr("replay_online(): features must be (n P, 15) = (16, 15), got (15, 15)")));
  EXPECT_THAT(
      [&] {
        replay_online(reward, 3, features.topRows(12), actions.topRows(12), valid.head(12),
                      situation);
      },
      ThrowsMessage<std::invalid_argument>(HasSubstr("not a multiple of K")));
}

// --- the closed loop ---

PlannerParams small_params() {
  PlannerParams p;
  p.tree.branching = PolicyTreeParams::branching_for(512);
  return p;
}

TEST(ClosedLoopReward, TheEncoderBootstrapsTheFirstCycleAndTheDriveSurvivesFailures) {
  const Scenario sc = Scenario::load(test::data_path("straight.json"));
  Planner planner(sc, small_params());
  auto runtime = std::make_unique<FakeRuntime>();
  int call = 0;
  // theta = the default weights scaled by 1 + call / 10; calls 4..6 fail.
  runtime->fn = [&](const float*, const float*, const uint8_t*, int, std::vector<float>& out) {
    ++call;
    if (call >= 4 && call <= 6) throw std::runtime_error("inference failed");
    const Eigen::VectorXd d = test::theta_default();
    out.resize(kNumFeatures);
    for (int j = 0; j < kNumFeatures; ++j) out[j] = static_cast<float>(d[j] * (1.0 + call / 10.0));
  };
  OnlineReward reward(std::make_unique<EncoderReward>(std::move(runtime), test::theta_default(),
                                                      encoder_info(64, 1)),
                      test::theta_default());
  ClosedLoopParams params;
  params.cycles = 12;
  const auto log = drive_closed_loop(planner, sc.ego, reward, params);
  ASSERT_EQ(log.size(), 12u) << "failed inferences never stop the drive";
  const double d0 = test::theta_default()[0];
  // Cycle 0 plans with the prediction from its own set (call 1), cycle 1 keeps it, cycle k >= 2
  // uses call k's prediction, made after cycle k - 1.
  EXPECT_NEAR(log[0].theta[0], d0 * 1.1, 1e-6);
  EXPECT_NEAR(log[1].theta[0], d0 * 1.1, 1e-6);
  EXPECT_NEAR(log[2].theta[0], d0 * 1.2, 1e-6);
  EXPECT_NEAR(log[3].theta[0], d0 * 1.3, 1e-6);
  for (int k = 4; k <= 6; ++k) {
    EXPECT_EQ(log[k].reward_status, RewardStatus::kFallback) << k;
    EXPECT_NEAR(log[k].theta[0], d0 * 1.3, 1e-6) << "the last good theta, cycle " << k;
  }
  EXPECT_EQ(log[7].reward_status, RewardStatus::kOk);
  EXPECT_NEAR(log[7].theta[0], d0 * 1.7, 1e-6);
  EXPECT_EQ(reward.failures(), 3);
  for (const auto& r : log) {
    EXPECT_EQ(r.status, PlanStatus::kOk);
    EXPECT_EQ(r.situation, situation_at(sc.segments, r.route_s_m));
    EXPECT_GE(r.timing.total_ms, r.inference_ms);
  }
}

TEST(ClosedLoopReward, CyclesWithoutAPolicySetInferNothing) {
  const Scenario sc = Scenario::load(test::data_path("straight.json"));
  Planner planner(sc, small_params());
  auto runtime = std::make_unique<FakeRuntime>();
  int calls = 0;
  runtime->fn = [&](const float*, const float*, const uint8_t*, int, std::vector<float>& out) {
    ++calls;
    out.assign(kNumFeatures, 1.0f);
  };
  OnlineReward reward(std::make_unique<EncoderReward>(std::move(runtime), test::theta_default(),
                                                      encoder_info(64, 1)),
                      test::theta_default());
  ClosedLoopParams params;
  params.cycles = 4;
  // 40 m beside the road: off the map every cycle, braking; the stale arrays are never used.
  const auto log = drive_closed_loop(planner, test::state_at(50.0, 40.0, 2.0), reward, params);
  ASSERT_EQ(log.size(), 4u);
  EXPECT_EQ(calls, 0);
  for (const auto& r : log) {
    EXPECT_EQ(r.status, PlanStatus::kOffMap);
    EXPECT_TRUE(r.fallback_brake);
    EXPECT_EQ(r.inference_ms, 0.0);
    EXPECT_DOUBLE_EQ(r.theta[0], test::theta_default()[0]);
  }
}

TEST(ClosedLoopReward, AFixedThetaDrivesLikeALinearModel) {
  const Scenario sc = Scenario::load(test::data_path("straight.json"));
  Planner a(sc, small_params()), b(sc, small_params());
  ClosedLoopParams params;
  params.cycles = 15;
  const auto fixed = drive_closed_loop(a, sc.ego, test::theta_default(), params);
  OnlineReward reward(std::make_unique<LinearReward>(test::theta_default()), test::theta_default());
  const auto learned = drive_closed_loop(b, sc.ego, reward, params);
  ASSERT_EQ(fixed.size(), learned.size());
  for (size_t k = 0; k < fixed.size(); ++k) {
    EXPECT_EQ(fixed[k].optimal_index, learned[k].optimal_index) << k;
    EXPECT_EQ(fixed[k].state.x, learned[k].state.x) << k;
  }
}

TEST(ClosedLoopReward, AnEncoderForAnotherPolicyCountIsRefusedBeforeDriving) {
  const Scenario sc = Scenario::load(test::data_path("straight.json"));
  Planner planner(sc, small_params());
  auto runtime = std::make_unique<FakeRuntime>();
  runtime->fn = [](const float*, const float*, const uint8_t*, int, std::vector<float>& out) {
    out.assign(kNumFeatures, 1.0f);
  };
  OnlineReward reward(std::make_unique<EncoderReward>(std::move(runtime), test::theta_default(),
                                                      encoder_info(1024, 1)),
                      test::theta_default());
  EXPECT_THAT([&] { drive_closed_loop(planner, sc.ego, reward, ClosedLoopParams{}); },
              ThrowsMessage<std::invalid_argument>(HasSubstr("K = 1024")));
}

// --- TorchScript archives ---

class TorchScript : public ::testing::Test {
 protected:
  void SetUp() override {
    if (!kWithTorch) GTEST_SKIP() << "this build has no libtorch (DSE_WITH_TORCH=OFF)";
  }
};

// theta_j of good.pt / good.pt2 on make_set(32) with policy 4 invalid.
void expect_good_closed_form(RewardModel& model) {
  PolicySet set = make_set(32);  // stride 4: policies 0, 4, ..., 28
  set.valid[4] = 0;
  Eigen::VectorXd theta(kNumFeatures);
  model.infer(set, {}, theta);
  // theta_j = 1 + mean over valid subset members of f[:, j] + 0.5 * mean of a[:, 0].
  double mean_p = 0.0;
  int n = 0;
  for (int i = 0; i < 8; ++i) {
    if (i == 1) continue;
    mean_p += 4 * i;
    ++n;
  }
  mean_p /= n;
  for (int j = 0; j < kNumFeatures; ++j) {
    EXPECT_NEAR(theta[j], 1.0 + mean_p + j / 10.0 + 0.5 * 10.0 * mean_p, 1e-4) << j;
  }
}

TEST_F(TorchScript, AGoodArchiveLoadsWithItsMetadataAndComputesItsClosedForm) {
  auto model = load_reward_model(encoder("good"));
  const RewardModelInfo& info = model->info();
  EXPECT_EQ(info.model, "encoder");
  EXPECT_EQ(info.subset, 8);
  EXPECT_EQ(info.history, 2);
  EXPECT_EQ(info.run_id, "test-encoder");
  expect_good_closed_form(*model);
}

TEST_F(TorchScript, BrokenArchivesFailAtLoadWithAClearMessage) {
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"wrong_shape", "encoder output has 14 values, expected 15"},
      {"no_meta", "has no dse_meta.json"},
      {"not_encoder", "must hold an encoder"},
      {"old_schema", "schema_version 0 is not supported"},
      {"truncated", "is damaged: truncated"},
      {"bitflip", "does not match its CRC-32"},
      {"does_not_exist", "cannot read the file"},
  };
  for (const auto& [name, message] : cases) {
    const std::string path = encoder(name);
    EXPECT_THAT([&] { load_reward_model(path); },
                ThrowsMessage<std::invalid_argument>(AllOf(HasSubstr(path), HasSubstr(message))))
        << name;
  }
}

TEST_F(TorchScript, RuntimeFailuresFallBackToTheLastGoodTheta) {
  for (const std::string name : {"nan", "raises"}) {
    OnlineReward reward(load_reward_model(encoder(name)), test::theta_default());
    reward.start({});
    PolicySet set = make_set(8);
    const Eigen::VectorXd good = reward.next(set, {});
    ASSERT_EQ(reward.status(), RewardStatus::kOk) << name << ": " << reward.last_error();
    set.features(0, 0) = 5000.0f;  // the archives fail on features above 1000
    EXPECT_TRUE(reward.next(set, {}).isApprox(good)) << name;
    EXPECT_EQ(reward.status(), RewardStatus::kFallback) << name;
    EXPECT_THAT(reward.last_error(),
                HasSubstr(name == "nan" ? "is not finite" : "feature out of range"));
    EXPECT_EQ(reward.failures(), 1);
  }
}

// --- AOTInductor packages (the second runtime) ---

using Aoti = TorchScript;

TEST_F(Aoti, AGoodPackageLoadsWithItsMetadataAndComputesTheSameClosedForm) {
  auto model = load_reward_model(encoder("good", ".pt2"));
  const RewardModelInfo& info = model->info();
  EXPECT_EQ(info.model, "encoder");
  EXPECT_EQ(info.subset, 8);
  EXPECT_EQ(info.history, 2);
  expect_good_closed_form(*model);
}

TEST_F(Aoti, ForeignOrDamagedPackagesFailAtLoadWithAClearMessage) {
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"foreign_isa", "compiled for the instruction set \"NEON\""},
      {"bitflip", ".so\": its data does not match its CRC-32"},
      {"wrong_k", "unmatched dim value at 1, expected: 8, but got: 16"},
  };
  for (const auto& [name, message] : cases) {
    const std::string path = encoder(name, ".pt2");
    EXPECT_THAT([&] { load_reward_model(path); },
                ThrowsMessage<std::invalid_argument>(AllOf(HasSubstr(path), HasSubstr(message))))
        << name;
  }
}

TEST(CpuIsa, TheInstructionSetsOfThisCpuAreAcceptedAndOthersRefusedByName) {
  EXPECT_EQ(cpu_isa_problem(""), "");
  EXPECT_EQ(cpu_isa_problem("INVALID_VEC_ISA"), "");
#if defined(__x86_64__)
  __builtin_cpu_init();
  const bool avx2 = __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
  EXPECT_EQ(cpu_isa_problem("AVX2").empty(), avx2);
  const bool avx512 = __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512bw") &&
                      __builtin_cpu_supports("avx512vl") && __builtin_cpu_supports("avx512dq");
  EXPECT_EQ(cpu_isa_problem("avx512").empty(), avx512);
  if (!avx512) EXPECT_THAT(cpu_isa_problem("AVX512"), HasSubstr("this CPU lacks avx512"));
#endif
  EXPECT_THAT(cpu_isa_problem("SVE256"), HasSubstr("SVE256 is not one dse can check"));
}

}  // namespace
}  // namespace dse
