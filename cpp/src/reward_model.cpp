#include "dse/reward_model.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <nlohmann/json.hpp>
#include <set>
#include <stdexcept>

#include "dse/check.hpp"
#include "dse/json_file.hpp"

namespace dse {

using nlohmann::json;

namespace {

[[noreturn]] void fail(const std::string& path, const std::string& what) {
  throw std::invalid_argument("reward model " + path + ": " + what);
}

Eigen::VectorXd read_weights(const json& value, const std::string& path, const std::string& field) {
  if (!value.is_array() || value.size() != kNumFeatures) {
    fail(path, field + " must be a list of " + std::to_string(kNumFeatures) + " weights, got " +
                   (value.is_array() ? std::to_string(value.size()) + " entries" : value.dump()));
  }
  Eigen::VectorXd theta(kNumFeatures);
  for (int i = 0; i < kNumFeatures; ++i) {
    if (!value[i].is_number()) {
      fail(path, field + "[" + std::to_string(i) + "] must be a number, got " + value[i].dump());
    }
    theta[i] = value[i].get<double>();
  }
  const std::string why = theta_error(theta, field);
  if (!why.empty()) fail(path, why);
  return theta;
}

// `prefix` names the object `doc` is in the file ("encoder.", "trained_on."; "" at the top),
// so that a message names the field as the file spells it.
const json& member(const json& doc, const std::string& key, const std::string& path,
                   const std::string& prefix = "") {
  if (!doc.contains(key)) fail(path, "missing field \"" + prefix + key + "\"");
  return doc.at(key);
}

std::string string_member(const json& doc, const std::string& key, const std::string& path,
                          const std::string& prefix = "") {
  const json& v = member(doc, key, path, prefix);
  if (!v.is_string()) fail(path, prefix + key + " must be a string, got " + v.dump());
  return v.get<std::string>();
}

// `hi` bounds what the model's buffers are sized by (a corrupt 2e9 must not end in bad_alloc).
int int_member(const json& doc, const std::string& key, const std::string& path,
               const std::string& prefix, int lo, int hi = std::numeric_limits<int>::max()) {
  const json& v = member(doc, key, path, prefix);
  if (!v.is_number_integer() || v.get<int64_t>() < lo || v.get<int64_t>() > hi) {
    const bool capped = hi < std::numeric_limits<int>::max();
    fail(path, prefix + key + " must be an integer >= " + std::to_string(lo) +
                   (capped ? " and <= " + std::to_string(hi) : "") + ", got " + v.dump());
  }
  return v.get<int>();
}

RowMatrixXd read_psi_by_situation(const json& doc, int clusters, const std::string& path) {
  const json& by = member(doc, "psi_by_situation", path);
  if (!by.is_object()) fail(path, "psi_by_situation must be {\"1\": [...], ..., \"4\": [...]}");
  RowMatrixXd out(4, clusters);
  for (int s = 1; s <= 4; ++s) {
    const std::string key = std::to_string(s);
    const std::string field = "psi_by_situation." + key;
    if (!by.contains(key)) fail(path, "psi_by_situation has no situation \"" + key + "\"");
    const json& row = by.at(key);
    if (!row.is_array() || static_cast<int>(row.size()) != clusters) {
      fail(path, field + " must have one prior per cluster (" + std::to_string(clusters) +
                     "), got " + row.dump());
    }
    for (int c = 0; c < clusters; ++c) {
      if (!row[c].is_number() || !std::isfinite(row[c].get<double>()) || row[c].get<double>() < 0) {
        fail(path, field + "[" + std::to_string(c) + "] must be a finite number >= 0, got " +
                       row[c].dump());
      }
      out(s - 1, c) = row[c].get<double>();
    }
    const double sum = out.row(s - 1).sum();
    if (!(sum > 0.0)) fail(path, field + " must not be all zero");
    if (!std::isfinite(sum)) fail(path, field + " must sum to a finite number, got inf");
    out.row(s - 1) /= sum;
  }
  return out;
}

}  // namespace

// --- metadata ---

RewardModelInfo parse_reward_meta(const std::string& json_text, const std::string& path) {
  const json doc = parse_json_text(json_text, "reward model " + path);
  if (!doc.is_object()) fail(path, "expected a JSON object");
  if (!doc.contains("kind") || doc.at("kind") != "dse-reward-model") {
    fail(path, "not a dse reward model (kind must be \"dse-reward-model\", got " +
                   (doc.contains("kind") ? doc.at("kind").dump() : std::string("none")) + ")");
  }
  const json& version = member(doc, "schema_version", path);
  if (!version.is_number_integer() || version.get<int64_t>() != kRewardSchemaVersion) {
    fail(path, "schema_version " + version.dump() + " is not supported (this dse reads version " +
                   std::to_string(kRewardSchemaVersion) + "); export the model again");
  }
  RewardModelInfo info;
  info.path = path;
  info.model = string_member(doc, "model", path);
  static const std::set<std::string> models = {"linear", "situation", "mixture", "encoder"};
  if (!models.count(info.model)) {
    fail(path,
         "model must be one of linear, situation, mixture, encoder; got \"" + info.model + "\"");
  }
  info.method = string_member(doc, "method", path);
  info.run_id = string_member(doc, "run_id", path);
  if (doc.contains("dse_version") && doc.at("dse_version").is_string()) {
    info.dse_version = doc.at("dse_version").get<std::string>();
  }
  const json& names = member(doc, "feature_names", path);
  const auto& expected = feature_names();
  bool same = names.is_array() && names.size() == expected.size();
  for (size_t i = 0; same && i < expected.size(); ++i) {
    same = names[i].is_string() && names[i].get<std::string>() == expected[i];
  }
  if (!same) {
    fail(path, "feature_names " + names.dump() +
                   " do not match this planner's 15 features in order (lon_acceleration, ..., "
                   "min_progress); the model was trained for another feature set");
  }
  if (doc.contains("trained_on")) {
    const json& t = doc.at("trained_on");
    if (!t.is_object()) fail(path, "trained_on must be an object, got " + t.dump());
    if (t.contains("scenarios")) {
      const json& s = t.at("scenarios");
      if (!s.is_array()) fail(path, "trained_on.scenarios must be a list of names");
      for (const json& name : s) {
        if (!name.is_string()) fail(path, "trained_on.scenarios must hold strings");
        info.trained_scenarios.push_back(name.get<std::string>());
      }
    }
    if (t.contains("policies"))
      info.trained_policies = int_member(t, "policies", path, "trained_on.", 0);
    if (t.contains("feature_definition_version")) {
      const int version = int_member(t, "feature_definition_version", path, "trained_on.", 1);
      if (version != kFeatureDefinitionVersion) {
        fail(path, "trained_on.feature_definition_version " + std::to_string(version) +
                       " is not this planner's " + std::to_string(kFeatureDefinitionVersion) +
                       ": the weights were learned for features this planner computes "
                       "otherwise; retrain on a buffer built by this planner");
      }
    }
    if (t.contains("sampling")) {
      const json& m = t.at("sampling");
      if (!m.is_object()) fail(path, "trained_on.sampling must be an object, got " + m.dump());
      auto positive = [&](const char* key) {
        const std::string field = std::string("trained_on.sampling.") + key;
        if (!m.contains(key)) fail(path, "missing field \"" + field + "\"");
        const json& v = m.at(key);
        if (!v.is_number() || !(v.get<double>() > 0.0) || !std::isfinite(v.get<double>())) {
          fail(path, field + " must be a positive number, got " + v.dump());
        }
        return v.get<double>();
      };
      info.trained_sample_jerk_mps3 = positive("sample_jerk_mps3");
      info.trained_accel_concentration = positive("accel_concentration");
    }
  }
  if (info.model == "encoder") {
    const json& e = member(doc, "encoder", path);
    if (!e.is_object()) fail(path, "encoder must be an object, got " + e.dump());
    info.architecture = string_member(e, "architecture", path, "encoder.");
    info.subset = int_member(e, "subset", path, "encoder.", 1, kMaxPolicies);
    info.history = int_member(e, "history", path, "encoder.", 1, kMaxEncoderHistory);
    const std::string rule = string_member(e, "subset_rule", path, "encoder.");
    if (rule != "stride") fail(path, "encoder.subset_rule \"" + rule + "\" is not supported");
  }
  return info;
}

std::unique_ptr<RewardModel> load_json_reward_model(const std::string& path) {
  const std::string text = read_file_bytes(path, "reward model " + path);
  if (text.compare(0, 4, "PK\x03\x04") == 0) {  // the zip magic of a TorchScript archive
    fail(path,
         "a TorchScript encoder archive, not a JSON model: encoders run through libtorch, in "
         "dse-plan --reward and dse-infer (load_reward_model)");
  }
  const std::string binary = utf8_error(text);
  if (!binary.empty()) {
    fail(path, "neither a JSON reward model (not UTF-8 text: " + binary +
                   ") nor a TorchScript archive (no zip header)");
  }
  RewardModelInfo info = parse_reward_meta(text, path);
  const json doc = parse_json_text(text, "reward model " + path);
  if (info.model == "linear") {
    return std::make_unique<LinearReward>(read_weights(member(doc, "theta", path), path, "theta"),
                                          info);
  }
  if (info.model == "situation") {
    const json& by = member(doc, "theta_by_situation", path);
    if (!by.is_object()) fail(path, "theta_by_situation must be {\"1\": [...], ..., \"4\": [...]}");
    RowMatrixXd theta(4, kNumFeatures);
    for (int s = 1; s <= 4; ++s) {
      const std::string key = std::to_string(s);
      if (!by.contains(key)) fail(path, "theta_by_situation has no situation \"" + key + "\"");
      theta.row(s - 1) = read_weights(by.at(key), path, "theta_by_situation." + key).transpose();
    }
    return std::make_unique<SituationReward>(theta, info);
  }
  if (info.model == "mixture") {
    const json& tc = member(doc, "theta_c", path);
    const json& psi = member(doc, "psi", path);
    if (!tc.is_array() || tc.empty()) fail(path, "theta_c must be a non-empty list of weights");
    if (!psi.is_array() || psi.size() != tc.size()) {
      fail(path, "psi must have one prior per cluster (" + std::to_string(tc.size()) + "), got " +
                     psi.dump());
    }
    const int n = static_cast<int>(tc.size());
    RowMatrixXd theta(n, kNumFeatures);
    Eigen::VectorXd prior(n);
    for (int c = 0; c < n; ++c) {
      theta.row(c) = read_weights(tc[c], path, "theta_c[" + std::to_string(c) + "]").transpose();
      if (!psi[c].is_number() || !std::isfinite(psi[c].get<double>()) || psi[c].get<double>() < 0) {
        fail(path,
             "psi[" + std::to_string(c) + "] must be a finite number >= 0, got " + psi[c].dump());
      }
      prior[c] = psi[c].get<double>();
    }
    if (!(prior.sum() > 0.0)) fail(path, "psi must not be all zero");
    if (!std::isfinite(prior.sum())) fail(path, "psi must sum to a finite number, got inf");
    prior /= prior.sum();
    // "online_rule" (absent in files written before it existed: the paper's rule).
    const std::string rule =
        doc.contains("online_rule") && doc.at("online_rule").is_string()
            ? doc.at("online_rule").get<std::string>()
            : (doc.contains("online_rule") ? std::string("<not a string>") : std::string("paper"));
    if (rule == "paper") return std::make_unique<MixtureReward>(theta, prior, info);
    if (rule != "situation") {
      fail(path,
           "online_rule must be \"paper\" or \"situation\", got " + doc.at("online_rule").dump());
    }
    return std::make_unique<MixtureReward>(theta, prior, read_psi_by_situation(doc, n, path), info);
  }
  fail(path,
       "model \"" + info.model + "\" is not a JSON model (an encoder is a TorchScript archive)");
}

int situation_at(const std::vector<Segment>& segments, double s_m) {
  for (const Segment& seg : segments) {
    if (s_m >= seg.s_start_m && s_m < seg.s_end_m) return seg.situation;
  }
  return 0;
}

// --- linear / situation ---

LinearReward::LinearReward(const Eigen::VectorXd& theta, RewardModelInfo info) : theta_(theta) {
  // Not checked beyond the size: the planner reports unusable weights (kInvalidInput).
  if (theta_.size() != kNumFeatures) throw std::invalid_argument("LinearReward: theta needs 15");
  info_ = std::move(info);
  if (info_.model.empty()) info_.model = "linear";
}

void LinearReward::initial_theta(const RewardContext&, Eigen::Ref<Eigen::VectorXd> theta) {
  theta = theta_;
}

void LinearReward::infer(const PolicySet&, const RewardContext&,
                         Eigen::Ref<Eigen::VectorXd> theta) {
  theta = theta_;
}

SituationReward::SituationReward(const RowMatrixXd& theta_by_situation, RewardModelInfo info)
    : theta_(theta_by_situation) {
  if (theta_.rows() != 4 || theta_.cols() != kNumFeatures) {
    throw std::invalid_argument("SituationReward: theta must be (4, 15)");
  }
  info_ = std::move(info);
  if (info_.model.empty()) info_.model = "situation";
}

void SituationReward::initial_theta(const RewardContext& first, Eigen::Ref<Eigen::VectorXd> theta) {
  const int row = first.situation >= 1 && first.situation <= 4 ? first.situation - 1 : 0;
  theta = theta_.row(row).transpose();
}

void SituationReward::infer(const PolicySet&, const RewardContext& next,
                            Eigen::Ref<Eigen::VectorXd> theta) {
  initial_theta(next, theta);
}

// --- mixture ---

MixtureReward::MixtureReward(const RowMatrixXd& theta_c, const Eigen::VectorXd& psi,
                             RewardModelInfo info)
    : theta_c_(theta_c), psi_(psi) {
  if (theta_c_.rows() < 1 || theta_c_.cols() != kNumFeatures || psi_.size() != theta_c_.rows()) {
    throw std::invalid_argument("MixtureReward: theta_c must be (N, 15) and psi (N)");
  }
  info_ = std::move(info);
  if (info_.model.empty()) info_.model = "mixture";
  log_psi_ = psi_.array().max(1e-12).log();
  lse_.resize(psi_.size());
  best_.resize(psi_.size());
  reset();
}

MixtureReward::MixtureReward(const RowMatrixXd& theta_c, const Eigen::VectorXd& psi,
                             const RowMatrixXd& psi_by_situation, RewardModelInfo info)
    : MixtureReward(theta_c, psi, std::move(info)) {
  if (psi_by_situation.rows() != 4 || psi_by_situation.cols() != psi_.size()) {
    throw std::invalid_argument("MixtureReward: psi_by_situation must be (4, N)");
  }
  psi_by_situation_ = psi_by_situation;
}

void MixtureReward::reset() { beta_ = psi_; }

void MixtureReward::situation_beta(int situation) {
  if (situation >= 1 && situation <= 4) {
    beta_ = psi_by_situation_.row(situation - 1).transpose();
  } else {
    beta_ = psi_;
  }
}

void MixtureReward::initial_theta(const RewardContext& first, Eigen::Ref<Eigen::VectorXd> theta) {
  if (by_situation()) {
    situation_beta(first.situation);
  } else {
    beta_ = psi_;
  }
  theta.noalias() = theta_c_.transpose() * beta_;
}

void MixtureReward::infer(const PolicySet& set, const RewardContext& next,
                          Eigen::Ref<Eigen::VectorXd> theta) {
  if (by_situation()) {
    situation_beta(next.situation);
    theta.noalias() = theta_c_.transpose() * beta_;
    return;
  }
  const int opt = set.optimal_index;
  const int p_count = static_cast<int>(set.valid.size());
  const bool usable = set.num_valid > 0 && opt >= 0 && opt < p_count && set.valid[opt] &&
                      set.features.rows() == p_count && set.features.cols() == kNumFeatures;
  if (!usable) {
    beta_ = psi_;  // no evidence: the priors
  } else {
    // log p(pi* | theta_c) = -theta_c . f* - logsumexp_valid(-theta_c . f), streaming.
    const int n = static_cast<int>(psi_.size());
    best_.setConstant(-std::numeric_limits<double>::infinity());
    lse_.setZero();
    for (int p = 0; p < p_count; ++p) {
      if (!set.valid[p]) continue;
      const auto f = set.features.row(p).cast<double>();
      for (int c = 0; c < n; ++c) {
        const double logit = -theta_c_.row(c).dot(f);
        if (logit > best_[c]) {
          lse_[c] = lse_[c] * std::exp(best_[c] - logit) + 1.0;
          best_[c] = logit;
        } else {
          lse_[c] += std::exp(logit - best_[c]);
        }
      }
    }
    const auto f_opt = set.features.row(opt).cast<double>();
    double top = -std::numeric_limits<double>::infinity();
    for (int c = 0; c < n; ++c) {
      const double evidence = -theta_c_.row(c).dot(f_opt) - (best_[c] + std::log(lse_[c]));
      beta_[c] = log_psi_[c] + evidence;
      top = std::max(top, beta_[c]);
    }
    beta_ = (beta_.array() - top).exp();
    beta_ /= beta_.sum();
  }
  theta.noalias() = theta_c_.transpose() * beta_;
}

// --- encoder ---

EncoderReward::EncoderReward(std::unique_ptr<EncoderRuntime> runtime,
                             const Eigen::VectorXd& fallback, RewardModelInfo info)
    : runtime_(std::move(runtime)), fallback_(fallback) {
  if (!runtime_) throw std::invalid_argument("EncoderReward: no runtime");
  if (fallback_.size() != kNumFeatures) throw std::invalid_argument("EncoderReward: fallback size");
  info_ = std::move(info);
  info_.runtime = runtime_->name();
  if (info_.subset < 1 || info_.history < 1) {
    throw std::invalid_argument("EncoderReward: subset and history must be >= 1");
  }
  const size_t k = static_cast<size_t>(info_.subset);
  features_.resize(k * kNumFeatures);
  actions_.resize(k * kNumActions);
  valid_.resize(k);
  out_.reserve(64);
  history_.resize(info_.history, kNumFeatures);
}

void EncoderReward::reset() { count_ = next_ = 0; }

void EncoderReward::initial_theta(const RewardContext&, Eigen::Ref<Eigen::VectorXd> theta) {
  reset();
  theta = fallback_;
}

void EncoderReward::check_planner(int num_policies) const {
  if (num_policies < info_.subset || num_policies % info_.subset) {
    throw std::invalid_argument(
        "reward model " + info_.path + ": the encoder takes K = " + std::to_string(info_.subset) +
        " policies (every P/K-th); the planner's P = " + std::to_string(num_policies) +
        " is not a multiple of K");
  }
}

void EncoderReward::infer(const PolicySet& set, const RewardContext&,
                          Eigen::Ref<Eigen::VectorXd> theta) {
  const int p_count = static_cast<int>(set.valid.size());
  const int k = info_.subset;
  if (p_count < k || p_count % k || set.features.rows() != p_count ||
      set.actions.rows() != p_count) {
    throw std::invalid_argument("encoder: the policy set has " + std::to_string(p_count) +
                                " policies, not a multiple of K = " + std::to_string(k));
  }
  const int stride = p_count / k;
  for (int i = 0; i < k; ++i) {
    const int p = i * stride;
    const bool ok = set.valid[p] != 0;
    valid_[i] = ok;
    for (int j = 0; j < kNumFeatures; ++j) {
      features_[static_cast<size_t>(i) * kNumFeatures + j] = ok ? set.features(p, j) : 0.0f;
    }
    for (int j = 0; j < kNumActions; ++j) {
      actions_[static_cast<size_t>(i) * kNumActions + j] = ok ? set.actions(p, j) : 0.0f;
    }
  }
  out_.clear();
  runtime_->run(features_.data(), actions_.data(), valid_.data(), k, out_);
  if (out_.size() != static_cast<size_t>(kNumFeatures)) {
    throw std::runtime_error("encoder output has " + std::to_string(out_.size()) +
                             " values, expected " + std::to_string(kNumFeatures));
  }
  for (int j = 0; j < kNumFeatures; ++j) {
    if (!std::isfinite(out_[j]) || out_[j] < 0.0f || out_[j] > kThetaMax) {
      throw std::runtime_error("encoder output theta[" + std::to_string(j) + "] (" +
                               feature_names()[j] + ") = " + format_value(out_[j]) +
                               " is not finite and in [0, " + format_value(kThetaMax) + "]");
    }
    history_(next_, j) = out_[j];
  }
  next_ = (next_ + 1) % info_.history;
  count_ = std::min(count_ + 1, info_.history);
  theta.setZero();
  for (int r = 0; r < count_; ++r) theta += history_.row(r).transpose();
  theta /= count_;
}

// --- online ---

const char* to_string(RewardStatus status) {
  switch (status) {
    case RewardStatus::kOk:
      return "ok";
    case RewardStatus::kFallback:
      return "fallback";
  }
  return "unknown";
}

OnlineReward::OnlineReward(std::unique_ptr<RewardModel> model, const Eigen::VectorXd& fallback)
    : model_(std::move(model)), fallback_(fallback) {
  if (!model_) throw std::invalid_argument("OnlineReward: no model");
  if (fallback_.size() != kNumFeatures) {
    throw std::invalid_argument("OnlineReward: the fallback theta needs 15 weights, got " +
                                std::to_string(fallback_.size()));
  }
  theta_ = fallback_;
  candidate_.resize(kNumFeatures);
}

void OnlineReward::accept_or_fall_back(bool ok, const std::string& error) {
  std::string why = error;
  if (ok) {
    why = theta_error(candidate_);
    ok = why.empty();
  }
  if (ok) {
    theta_ = candidate_;
    has_good_ = true;
    status_ = RewardStatus::kOk;
    return;
  }
  ++failures_;
  last_error_ = why;
  status_ = RewardStatus::kFallback;
  if (!has_good_) theta_ = fallback_;  // else: the last good theta stays
}

namespace {

// Runs f(); false with the message when it throws anything.
template <class F>
bool guarded(F&& f, std::string* error) {
  try {
    f();
    return true;
  } catch (const std::exception& e) {
    *error = e.what();
  } catch (...) {
    *error = "unknown exception";
  }
  return false;
}

}  // namespace

const Eigen::VectorXd& OnlineReward::start(const RewardContext& first) {
  has_good_ = false;
  std::string error;
  const bool ok = guarded(
      [&] {
        model_->reset();
        model_->initial_theta(first, candidate_);
      },
      &error);
  accept_or_fall_back(ok, error);
  if (ok && status_ == RewardStatus::kOk && model_->bootstraps()) {
    has_good_ = false;  // the encoder's first theta is only the configured fallback
  }
  return theta_;
}

const Eigen::VectorXd& OnlineReward::next(const PolicySet& set, const RewardContext& next) {
  const auto t0 = std::chrono::steady_clock::now();
  std::string error;
  const bool ok = guarded([&] { model_->infer(set, next, candidate_); }, &error);
  ++inferences_;
  accept_or_fall_back(ok, error);
  inference_ms_ =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  return theta_;
}

// --- replay of recorded cycles ---

namespace {

// The planner's selection (Planner::select with policy_value): -theta . f summed in feature
// order in float32, the first maximum over the valid policies.
void select_optimal(PolicySet& set, const Eigen::VectorXd& theta) {
  float th[kNumFeatures];
  for (int i = 0; i < kNumFeatures; ++i) th[i] = static_cast<float>(theta[i]);
  set.optimal_index = -1;
  float best = -std::numeric_limits<float>::infinity();
  const int p_count = static_cast<int>(set.valid.size());
  for (int p = 0; p < p_count; ++p) {
    const float* f = set.features.row(p).data();
    float value = 0.0f;
    for (int i = 0; i < kNumFeatures; ++i) value -= th[i] * f[i];
    set.value[p] = value;
    if (set.valid[p] && (set.optimal_index < 0 || value > best)) {
      best = value;
      set.optimal_index = p;
    }
  }
  set.status = set.num_valid > 0 ? PlanStatus::kOk : PlanStatus::kNoValidPolicy;
}

}  // namespace

OnlineReplay replay_online(OnlineReward& reward, int num_policies,
                           const Eigen::Ref<const RowMatrixXf>& features,
                           const Eigen::Ref<const RowMatrixXf>& actions,
                           const Eigen::Ref<const Eigen::Matrix<uint8_t, Eigen::Dynamic, 1>>& valid,
                           const Eigen::Ref<const Eigen::VectorXi>& situation) {
  const std::string where = "replay_online(): ";
  const int n = static_cast<int>(situation.size());
  if (num_policies < 1) {
    throw std::invalid_argument(where + "num_policies must be >= 1, got " +
                                std::to_string(num_policies));
  }
  if (n < 1) throw std::invalid_argument(where + "needs at least one cycle, got 0");
  const Eigen::Index rows = static_cast<Eigen::Index>(n) * num_policies;
  const auto shape = [](Eigen::Index r, Eigen::Index c) {
    return "(" + std::to_string(r) + ", " + std::to_string(c) + ")";
  };
  if (features.rows() != rows || features.cols() != kNumFeatures) {
    throw std::invalid_argument(where + "features must be (n P, 15) = " + shape(rows, 15) +
                                ", got " + shape(features.rows(), features.cols()));
  }
  if (actions.rows() != rows || actions.cols() != kNumActions) {
    throw std::invalid_argument(where + "actions must be (n P, 8) = " + shape(rows, 8) + ", got " +
                                shape(actions.rows(), actions.cols()));
  }
  if (valid.size() != rows) {
    throw std::invalid_argument(where + "valid must hold n P = " + std::to_string(rows) +
                                " entries, got " + std::to_string(valid.size()));
  }
  reward.model().check_planner(num_policies);
  OnlineReplay out;
  out.theta.resize(n, kNumFeatures);
  out.status.resize(n);
  out.optimal_index.resize(n);
  PolicySet set;
  set.valid.resize(num_policies);
  set.invalid_reason.assign(num_policies, 0);
  set.value.resize(num_policies);
  set.num_evaluated = num_policies;
  const auto load = [&](int k) {
    const Eigen::Index first = static_cast<Eigen::Index>(k) * num_policies;
    set.features = features.middleRows(first, num_policies);
    set.actions = actions.middleRows(first, num_policies);
    set.num_valid = 0;
    for (int p = 0; p < num_policies; ++p) {
      set.valid[p] = valid[first + p] != 0;
      set.num_valid += set.valid[p];
    }
  };
  RewardContext ctx{situation[0]};
  Eigen::VectorXd theta = reward.start(ctx);
  RewardStatus status = reward.status();
  const bool bootstraps = reward.model().bootstraps();
  for (int k = 0; k < n; ++k) {
    load(k);
    select_optimal(set, theta);
    bool inferred = false;
    if (k == 0 && bootstraps) {  // no predecessor: the first cycle's weights from its own set
      theta = reward.next(set, ctx);
      status = reward.status();
      select_optimal(set, theta);
      inferred = true;
    }
    out.theta.row(k) = theta.transpose();
    out.status[k] = status;
    out.optimal_index[k] = set.optimal_index;
    if (k + 1 < n) {
      ctx.situation = situation[k + 1];
      if (!inferred) {
        theta = reward.next(set, ctx);
        status = reward.status();
      }
    }
  }
  return out;
}

}  // namespace dse
