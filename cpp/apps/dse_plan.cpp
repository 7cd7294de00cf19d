// dse-plan: drive a scenario closed loop (receding horizon, 10 Hz) with a linear reward theta or
// a learned reward model (--reward: an exported encoder or JSON model, docs/reward-models.md),
// writing the driven trajectory, per-cycle timing and weights, and the resolved configuration.
// --serve drives one scenario per line of stdin (a batch job's worker keeps one process: the
// libtorch runtime loads once).
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <thread>
#include <vector>

#include "dse/check.hpp"
#include "dse/closed_loop.hpp"
#include "dse/json_file.hpp"
#include "dse/planner.hpp"
#include "dse/reward_loader.hpp"
#include "dse/scenario.hpp"

namespace {

using nlohmann::json;

// Most cycles a run may ask for (2.8 h at 10 Hz): the cycle log is reserved up front.
constexpr int kMaxCycles = 100000;

Eigen::VectorXd load_theta(const std::string& path) {
  json doc = dse::read_json_file(path, "--theta " + path);
  Eigen::VectorXd theta(dse::kNumFeatures);
  const auto defaults = dse::default_theta();
  for (int i = 0; i < dse::kNumFeatures; ++i) theta[i] = defaults[i];
  if (doc.is_object() && doc.contains("theta")) doc = doc.at("theta");
  if (doc.is_array()) {
    if (doc.size() != dse::kNumFeatures) {
      throw std::invalid_argument("--theta " + path + ": theta must have 15 entries, got " +
                                  std::to_string(doc.size()));
    }
    for (int i = 0; i < dse::kNumFeatures; ++i) {
      if (!doc[i].is_number()) {
        throw std::invalid_argument("--theta " + path + ": theta[" + std::to_string(i) +
                                    "] must be a number, got " + doc[i].dump());
      }
      theta[i] = doc[i].get<double>();
    }
  } else if (doc.is_object()) {
    // {"name": weight, ...}: named weights override the defaults.
    const auto& names = dse::feature_names();
    for (const auto& [key, value] : doc.items()) {
      const auto it = std::find(names.begin(), names.end(), key);
      if (it == names.end()) {
        throw std::invalid_argument("--theta " + path + ": unknown feature \"" + key + "\"");
      }
      if (!value.is_number()) {
        throw std::invalid_argument("--theta " + path + ": " + key + " must be a number, got " +
                                    value.dump());
      }
      theta[it - names.begin()] = value.get<double>();
    }
  } else {
    throw std::invalid_argument("--theta " + path +
                                ": expected a list of 15 weights or {\"name\": weight}");
  }
  dse::check_theta(theta, "--theta " + path);
  return theta;
}

/// Everything one drive is configured by (the command line's options).
struct Options {
  std::string scenario_path, theta_path, reward_path, out_dir = "dse-plan-out";
  int cycles = 100, policies = 16384, threads = 2, inference_threads = 1;
  uint64_t seed = 0;
  double deadline_ms = 0.0, horizon_s = 5.0, dt_s = 0.1, start_time_s = 0.0;
  bool no_prefetch = false, realtime = false;
  double sample_jerk = dse::PlannerParams{}.vehicle.sample_jerk_mps3;
  double accel_concentration = dse::PlannerParams{}.tree.accel_concentration;
  std::string rollout = "auto";
  std::string predictor = "constant_velocity";
};

void add_options(CLI::App& app, Options& o) {
  app.add_option("scenario", o.scenario_path,
                 "scenario JSON (docs/scenario-format.md); required unless --serve");
  app.add_option("--theta", o.theta_path,
                 "JSON with 15 weights ([..] or {\"name\": w}); default: the built-in tuning");
  app.add_option("--reward", o.reward_path,
                 "learned reward: an encoder exported by `dse export` (TorchScript) or a JSON "
                 "model; --theta is then the fallback weights");
  app.add_option("--inference-threads", o.inference_threads,
                 "libtorch intra-op threads of the encoder (it shares the cores with the planner)")
      ->check(CLI::Range(1, 64));
  app.add_option("--cycles", o.cycles, "maximum number of 10 Hz cycles")
      ->check(CLI::Range(1, kMaxCycles));
  app.add_option("--out", o.out_dir, "output directory");
  app.add_option("--policies", o.policies, "policies per cycle (a power of two)");
  app.add_option("--threads", o.threads, "planner threads")->check(CLI::Range(1, 64));
  app.add_option("--seed", o.seed, "sampling seed");
  app.add_option("--start-time", o.start_time_s,
                 "scenario time (s) of the first cycle: the road users and lights are those of "
                 "that time; the ego starts from the scenario's ego state")
      ->check(CLI::Range(0.0, 1e9));
  app.add_option("--deadline-ms", o.deadline_ms, "anytime budget per cycle (0 = none)");
  app.add_option("--horizon", o.horizon_s, "planning horizon, s");
  app.add_option("--dt", o.dt_s, "integration step, s");
  app.add_option("--sample-jerk", o.sample_jerk,
                 "acceleration span of each control point around its parent's, m/s^3 (a "
                 "buffer's playback sample_jerk_mps3)");
  app.add_option("--accel-concentration", o.accel_concentration,
                 "acceleration samples spaced |u|^c around the parent's (>= 1; 1 = uniform)");
  app.add_flag("--no-map-prefetch", o.no_prefetch,
               "build every feature-map window inside the cycle that needs it (same results)");
  app.add_option("--rollout", o.rollout,
                 "rollout kernel: auto (the widest this CPU runs), scalar (the reference), sse2 or "
                 "avx2; all give the same policy sets")
      ->check(CLI::IsMember({"auto", "scalar", "sse2", "avx2"}));
  app.add_option("--predictor", o.predictor,
                 "the other road users' future: constant_velocity, constant_acceleration (the "
                 "acceleration of their recorded past second) or oracle (their recorded future)")
      ->check(CLI::IsMember({"constant_velocity", "constant_acceleration", "oracle"}));
  app.add_flag("--realtime", o.realtime,
               "run the cycles at the 10 Hz wall-clock rate of the vehicle, not back to back");
}

/// Drives one scenario as configured by `o` into o.out_dir (config.json, trajectory.csv,
/// summary.json). `serve`: a drive of --serve (no progress on stderr, no summary on stdout,
/// which carries the replies). Throws on bad input.
void drive(const Options& o, bool serve) {
  if (o.scenario_path.empty()) throw std::invalid_argument("a scenario JSON is required");
  const dse::Scenario scenario = dse::Scenario::load(o.scenario_path);
  Eigen::VectorXd theta(dse::kNumFeatures);
  const auto defaults = dse::default_theta();
  for (int i = 0; i < dse::kNumFeatures; ++i) theta[i] = defaults[i];
  if (!o.theta_path.empty()) theta = load_theta(o.theta_path);
  dse::PlannerParams params;
  params.tree.branching = dse::PolicyTreeParams::branching_for(o.policies);
  params.tree.seed = o.seed;
  params.tree.horizon_s = o.horizon_s;
  params.tree.dt_s = o.dt_s;
  params.tree.accel_concentration = o.accel_concentration;
  params.vehicle.sample_jerk_mps3 = o.sample_jerk;
  params.num_threads = o.threads;
  params.deadline_ms = o.deadline_ms;
  params.prefetch_maps = !o.no_prefetch;
  params.prediction = o.predictor == "oracle" ? dse::PredictionMode::kOracle
                      : o.predictor == "constant_acceleration"
                          ? dse::PredictionMode::kConstantAcceleration
                          : dse::PredictionMode::kConstantVelocity;
  for (const auto k : {dse::RolloutKernel::kAuto, dse::RolloutKernel::kScalar,
                       dse::RolloutKernel::kSse2, dse::RolloutKernel::kAvx2}) {
    if (o.rollout == dse::to_string(k)) params.rollout = k;
  }
  dse::Planner planner(scenario, params);
  dse::ClosedLoopParams loop;
  loop.cycles = o.cycles;
  loop.start_time_s = o.start_time_s;

  // The reward: a fixed theta, or a learned model with theta as its fallback.
  std::unique_ptr<dse::RewardModel> model;
  std::vector<std::string> warnings;
  if (o.reward_path.empty()) {
    model = std::make_unique<dse::LinearReward>(theta);
  } else {
    dse::RewardLoadOptions load;
    load.fallback = theta;
    load.inference_threads = o.inference_threads;
    model = dse::load_reward_model(o.reward_path, load);
    model->check_planner(planner.num_policies());
    const auto& info = model->info();
    const auto& trained = info.trained_scenarios;
    if (!trained.empty() &&
        std::find(trained.begin(), trained.end(), scenario.name) == trained.end()) {
      warnings.push_back("the model was not trained on scenario \"" + scenario.name +
                         "\" (trained on " + std::to_string(trained.size()) +
                         " other scenario(s)); it is used anyway");
    }
    if (info.trained_policies > 0 && info.trained_policies != planner.num_policies()) {
      warnings.push_back("the model was trained on policy sets of " +
                         std::to_string(info.trained_policies) + " policies, the planner samples " +
                         std::to_string(planner.num_policies()));
    }
    if (info.trained_sample_jerk_mps3 > 0.0 &&
        (info.trained_sample_jerk_mps3 != params.vehicle.sample_jerk_mps3 ||
         info.trained_accel_concentration != params.tree.accel_concentration)) {
      std::ostringstream msg;
      msg << "the model was trained on policy sets sampled with --sample-jerk "
          << info.trained_sample_jerk_mps3 << " --accel-concentration "
          << info.trained_accel_concentration << ", the planner samples "
          << params.vehicle.sample_jerk_mps3 << " / " << params.tree.accel_concentration;
      warnings.push_back(msg.str());
    }
    for (const auto& w : warnings) std::cerr << "dse-plan: warning: " << w << "\n";
  }
  dse::OnlineReward reward(std::move(model), theta);
  const auto& info = reward.model().info();

  std::filesystem::create_directories(o.out_dir);
  json config = {
      {"scenario", std::filesystem::absolute(o.scenario_path).string()},
      {"scenario_name", scenario.name},
      {"theta", std::vector<double>(theta.data(), theta.data() + theta.size())},
      {"feature_names", dse::feature_names()},
      {"cycles", o.cycles},
      {"cycle_s", loop.cycle_s},
      {"start_time_s", loop.start_time_s},
      {"policies", planner.num_policies()},
      {"branching", params.tree.branching},
      {"horizon_s", o.horizon_s},
      {"dt_s", o.dt_s},
      {"sample_jerk_mps3", o.sample_jerk},
      {"accel_concentration", o.accel_concentration},
      {"seed", o.seed},
      {"threads", o.threads},
      {"deadline_ms", o.deadline_ms},
      {"map_prefetch", params.prefetch_maps},
      {"rollout_kernel", dse::to_string(planner.rollout_kernel())},
      {"predictor", o.predictor},
      {"realtime", o.realtime},
      {"reward",
       {{"path", o.reward_path.empty() ? "" : std::filesystem::absolute(o.reward_path).string()},
        {"model", info.model},
        {"method", info.method},
        {"run_id", info.run_id},
        {"runtime", info.runtime},
        {"history", info.history},
        {"subset", info.subset},
        {"inference_threads", o.inference_threads},
        {"fallback_theta", std::vector<double>(theta.data(), theta.data() + theta.size())},
        {"warnings", warnings}}},
      {"dse_version", DSE_VERSION}};
  std::ofstream(o.out_dir + "/config.json") << config.dump(2) << "\n";

  std::ofstream csv(o.out_dir + "/trajectory.csv");
  csv << "cycle,t,x,y,yaw,v,a,steer,status,optimal_index,value,num_valid,fallback_brake,"
         "map_rebuilt,map_prefetched,route_s,lateral,map_ms,rollout_ms,select_ms,total_ms,"
         "situation,"
         "reward_status,inference_ms";
  for (const auto& name : dse::feature_names()) csv << ",theta_" << name;
  csv << "\n";
  csv << std::setprecision(10);
  int last_percent = -1;
  // A live bar on a terminal; a line per 10 % in logs.
  const bool tty = isatty(fileno(stderr));
  // --realtime: cycle k starts no earlier than k cycle periods after the first, as on the
  // vehicle (the time between cycles is the prefetch thread's).
  const auto loop_start = std::chrono::steady_clock::now();
  auto on_cycle = [&](const dse::CycleRecord& r) {
    if (o.realtime) {
      std::this_thread::sleep_until(
          loop_start + std::chrono::microseconds(std::llround(1e6 * loop.cycle_s * (r.cycle + 1))));
    }
    const auto& s = r.state;
    csv << r.cycle << ',' << r.time_s << ',' << s.x << ',' << s.y << ',' << s.yaw << ',' << s.v
        << ',' << s.a << ',' << s.steer << ',' << dse::to_string(r.status) << ',' << r.optimal_index
        << ',' << r.value << ',' << r.num_valid << ',' << int(r.fallback_brake) << ','
        << int(r.map_rebuilt) << ',' << int(r.map_prefetched) << ',' << r.route_s_m << ','
        << r.lateral_m << ',' << r.timing.map_ms << ',' << r.timing.rollout_ms << ','
        << r.timing.select_ms << ',' << r.timing.total_ms << ',' << r.situation << ','
        << dse::to_string(r.reward_status) << ',' << r.inference_ms;
    for (double w : r.theta) csv << ',' << w;
    csv << '\n';
    if (r.reward_status != dse::RewardStatus::kOk && reward.failures() <= 5) {
      std::cerr << "\ndse-plan: reward model failed at cycle " << r.cycle
                << ", keeping the last good theta: " << reward.last_error() << "\n";
    }
    csv.flush();  // a killed run keeps every finished cycle
    const int percent = 100 * (r.cycle + 1) / o.cycles;
    if (!serve && percent != last_percent && (tty || percent % 10 == 0)) {
      last_percent = percent;
      std::cerr << (tty ? "\r" : "") << "dse-plan: cycle " << r.cycle + 1 << "/" << o.cycles << " ["
                << std::string(percent / 5, '#') << std::string(20 - percent / 5, '.') << "] "
                << std::fixed << std::setprecision(1) << r.timing.total_ms << " ms  "
                << dse::to_string(r.status) << (tty ? "    " : "\n") << std::flush;
    }
  };
  const auto log = dse::drive_closed_loop(planner, scenario.ego, reward, loop, on_cycle);
  if (!serve) std::cerr << "\n";

  std::vector<double> total, map, inference;
  int ok = 0, fallback = 0, prefetched = 0;
  for (const auto& r : log) {
    total.push_back(r.timing.total_ms);
    inference.push_back(r.inference_ms);
    if (r.map_rebuilt) map.push_back(r.timing.map_ms);
    prefetched += r.map_prefetched;
    ok += r.status == dse::PlanStatus::kOk;
    fallback += r.fallback_brake;
  }
  auto percentile = [](std::vector<double> v, double q) {
    if (v.empty()) return 0.0;
    std::sort(v.begin(), v.end());
    return v[static_cast<size_t>(std::lround(q * (v.size() - 1)))];
  };
  json summary = {{"cycles", log.size()},
                  {"cycles_ok", ok},
                  {"fallback_brakes", fallback},
                  {"route_length_m", planner.route().length()},
                  {"final_route_s_m", log.empty() ? 0.0 : log.back().route_s_m},
                  {"cycle_ms_median", percentile(total, 0.5)},
                  {"cycle_ms_p99", percentile(total, 0.99)},
                  {"map_builds", map.size()},
                  {"map_prefetched", prefetched},
                  {"map_build_ms_median", percentile(map, 0.5)},
                  {"inference_ms_median", percentile(inference, 0.5)},
                  {"inference_ms_p99", percentile(inference, 0.99)},
                  {"reward_model", info.model},
                  {"reward_inferences", reward.inferences()},
                  {"reward_failures", reward.failures()},
                  {"reward_last_error", reward.last_error()},
                  {"warnings", warnings}};
  std::ofstream(o.out_dir + "/summary.json") << summary.dump(2) << "\n";
  if (!serve) std::cout << summary.dump(2) << std::endl;
}

/// --serve: drives one scenario per line of stdin, each line a JSON array of this command's
/// arguments (as on its command line, without --serve), and answers each on a line of stdout:
/// {"ok": true} or {"ok": false, "error": "..."}. One process serves many drives, so the libtorch
/// runtime loads once (about half a second per drive of `dse closed-loop`'s encoders); each
/// drive is exactly that of a separate call with the same arguments. Ends at end of input.
int serve() {
  std::string line;
  while (std::getline(std::cin, line)) {
    json reply = {{"ok", true}};
    try {
      const json args = json::parse(line);
      if (!args.is_array()) throw std::invalid_argument("a request must be a JSON array");
      std::vector<std::string> argv;
      for (const auto& a : args) {
        if (!a.is_string()) throw std::invalid_argument("every argument must be a string");
        argv.push_back(a.get<std::string>());
      }
      std::reverse(argv.begin(), argv.end());  // CLI11 takes them last first
      CLI::App app{"dse-plan --serve request"};
      Options o;
      add_options(app, o);
      app.parse(argv);
      drive(o, true);
    } catch (const CLI::ParseError& e) {
      reply = {{"ok", false}, {"error", std::string("bad arguments: ") + e.what()}};
    } catch (const std::exception& e) {
      reply = {{"ok", false}, {"error", e.what()}};
    }
    // A message may quote bytes that are not UTF-8 (a parse error's context, a path): they
    // are replaced, never a failure to encode. endl flushes: the client waits for the line.
    std::cout << reply.dump(-1, ' ', false, json::error_handler_t::replace) << std::endl;
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"dse-plan: drive a scenario closed loop with the sampling MPC planner"};
  Options o;
  add_options(app, o);
  bool serve_mode = false;
  app.add_flag("--serve", serve_mode,
               "drive one scenario per line of stdin (a JSON array of the other arguments), "
               "answering {\"ok\": ...} per line on stdout; libtorch loads once");
  CLI11_PARSE(app, argc, argv);
  if (serve_mode) return serve();
  try {
    drive(o, false);
    return 0;
  } catch (const std::exception& e) {
    std::cerr << "dse-plan: error: " << e.what() << std::endl;
    return 2;
  }
}
