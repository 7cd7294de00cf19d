// dse-infer: run recorded policy sets through a reward model file, exactly as the closed loop
// does (docs/reward-models.md, "Online semantics"), and write the theta of every cycle. The
// parity test compares its output with the Python model's.
//
//   dse-infer MODEL CYCLES.json --out THETA.json
//   CYCLES.json: {"cycles": [{"features": [[15] x P], "actions": [[8] x P], "valid": [P],
//                             "situation": 1..4 (optional)}, ...]}  (consecutive cycles)
//   THETA.json:  {"theta": [[15] per cycle], "status": [...], "failures": n, "info": {...}}
#include <CLI/CLI.hpp>
#include <cmath>
#include <fstream>
#include <iostream>
#include <limits>
#include <nlohmann/json.hpp>

#include "dse/json_file.hpp"
#include "dse/reward_loader.hpp"

namespace {

using nlohmann::json;

void bad_input(const std::string& where, const std::string& what) {
  throw std::invalid_argument("cycles " + where + ": " + what);
}

// Reads cycle `k` into `set` and values it under `theta` as the planner would.
void read_cycle(const json& c, int k, dse::PolicySet& set) {
  const std::string where = "[" + std::to_string(k) + "]";
  if (!c.is_object()) bad_input(where, "must be an object");
  // References into the document (a ternary with a temporary would copy every array).
  static const json kNone;
  const json& f = c.contains("features") ? c.at("features") : kNone;
  const json& a = c.contains("actions") ? c.at("actions") : kNone;
  const json& v = c.contains("valid") ? c.at("valid") : kNone;
  if (!f.is_array() || !a.is_array() || !v.is_array() || f.empty() || f.size() != a.size() ||
      f.size() != v.size()) {
    bad_input(where, "features, actions and valid must be non-empty lists of equal length");
  }
  const int p = static_cast<int>(f.size());
  set.features.resize(p, dse::kNumFeatures);
  set.actions.resize(p, dse::kNumActions);
  set.valid.assign(p, 0);
  set.num_valid = 0;
  for (int i = 0; i < p; ++i) {
    if (!f[i].is_array() || f[i].size() != dse::kNumFeatures || !a[i].is_array() ||
        a[i].size() != dse::kNumActions) {
      bad_input(where, "policy " + std::to_string(i) + ": features need 15 and actions 8 values");
    }
    for (int j = 0; j < dse::kNumFeatures; ++j) {
      set.features(i, j) =
          f[i][j].is_number() ? f[i][j].get<float>() : std::numeric_limits<float>::quiet_NaN();
    }
    for (int j = 0; j < dse::kNumActions; ++j) {
      set.actions(i, j) =
          a[i][j].is_number() ? a[i][j].get<float>() : std::numeric_limits<float>::quiet_NaN();
    }
    set.valid[i] = v[i].is_boolean() ? v[i].get<bool>() : (v[i].is_number() && v[i] != 0);
    set.num_valid += set.valid[i];
  }
  set.value.assign(p, -std::numeric_limits<float>::infinity());
}

void select(dse::PolicySet& set, const Eigen::VectorXd& theta) {
  const Eigen::VectorXf th = theta.cast<float>();
  set.optimal_index = -1;
  float best = -std::numeric_limits<float>::infinity();
  for (int i = 0; i < static_cast<int>(set.valid.size()); ++i) {
    set.value[i] = -set.features.row(i).dot(th);
    if (set.valid[i] && (set.optimal_index < 0 || set.value[i] > best)) {
      best = set.value[i];
      set.optimal_index = i;
    }
  }
  set.status = set.num_valid > 0 ? dse::PlanStatus::kOk : dse::PlanStatus::kNoValidPolicy;
}

int situation_of(const json& c) {
  return c.is_object() && c.contains("situation") && c.at("situation").is_number_integer()
             ? c.at("situation").get<int>()
             : 1;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"dse-infer: run recorded policy sets through a reward model file"};
  std::string model_path, cycles_path, out_path = "theta.json";
  std::vector<double> fallback;
  int inference_threads = 1;
  app.add_option("model", model_path, "reward model (dse export)")->required();
  app.add_option("cycles", cycles_path, "policy sets of consecutive cycles (JSON)")->required();
  app.add_option("--out", out_path, "output JSON");
  app.add_option("--fallback-theta", fallback, "15 weights before the encoder's first output")
      ->expected(dse::kNumFeatures);
  app.add_option("--inference-threads", inference_threads, "libtorch intra-op threads");
  CLI11_PARSE(app, argc, argv);
  try {
    dse::RewardLoadOptions options;
    options.inference_threads = inference_threads;
    if (!fallback.empty()) options.fallback = Eigen::Map<Eigen::VectorXd>(fallback.data(), 15);
    auto model = dse::load_reward_model(model_path, options);
    const auto d = dse::default_theta();
    Eigen::VectorXd fb = options.fallback.size() ? options.fallback
                                                 : Eigen::Map<const Eigen::VectorXd>(d.data(), 15);
    const json doc = dse::read_json_file(cycles_path);
    if (!doc.is_object() || !doc.contains("cycles") || !doc.at("cycles").is_array() ||
        doc.at("cycles").empty()) {
      throw std::invalid_argument(cycles_path + ": expected {\"cycles\": [...]} with cycles");
    }
    const json& cycles = doc.at("cycles");
    const bool bootstraps = model->bootstraps();
    dse::OnlineReward reward(std::move(model), fb);
    dse::PolicySet set;
    read_cycle(cycles[0], 0, set);
    reward.model().check_planner(static_cast<int>(set.valid.size()));
    dse::RewardContext ctx{situation_of(cycles[0])};
    Eigen::VectorXd theta = reward.start(ctx);
    dse::RewardStatus status = reward.status();
    json out_theta = json::array(), out_status = json::array(), out_ms = json::array();
    for (size_t k = 0; k < cycles.size(); ++k) {
      if (k > 0) read_cycle(cycles[k], static_cast<int>(k), set);
      select(set, theta);
      bool inferred = false;
      if (k == 0 && bootstraps) {
        theta = reward.next(set, ctx);
        status = reward.status();
        select(set, theta);
        inferred = true;
      }
      out_theta.push_back(std::vector<double>(theta.data(), theta.data() + theta.size()));
      out_status.push_back(dse::to_string(status));
      if (k + 1 < cycles.size()) {
        ctx.situation = situation_of(cycles[k + 1]);
        if (!inferred) {
          theta = reward.next(set, ctx);
          status = reward.status();
        }
      }
      out_ms.push_back(reward.inference_ms());
    }
    const auto& info = reward.model().info();
    json out = {{"theta", out_theta},
                {"status", out_status},
                {"inference_ms", out_ms},
                {"failures", reward.failures()},
                {"last_error", reward.last_error()},
                {"info",
                 {{"model", info.model},
                  {"method", info.method},
                  {"run_id", info.run_id},
                  {"runtime", info.runtime},
                  {"subset", info.subset},
                  {"history", info.history}}}};
    std::ofstream(out_path) << out.dump() << "\n";
    return 0;
  } catch (const std::exception& e) {
    std::cerr << "dse-infer: error: " << e.what() << std::endl;
    return 2;
  }
}
