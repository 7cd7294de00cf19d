// Learned rewards for the planner: one small interface, `RewardModel`, that gives the weights
// theta for the next planning cycle from the cycle just planned, and `OnlineReward`, which wraps
// any model for the real-time loop (validation, fallback to the last good theta, counters,
// timing). The file formats and the online semantics are in docs/reward-models.md.
//
// Implementations: `LinearReward` (PIIRL), `SituationReward` (per-situation PIIRL),
// `MixtureReward` (PILIRL with its online cluster inference), `EncoderReward` (PIDIRL: the
// subset gather and the history smoothing) over an `EncoderRuntime`, the one place that knows
// the network runtime (TorchScript today, see reward_loader.hpp; another runtime implements
// `EncoderRuntime` and nothing else changes).
#pragma once

#include <Eigen/Core>
#include <memory>
#include <string>
#include <vector>

#include "dse/planner.hpp"
#include "dse/scenario.hpp"

namespace dse {

inline constexpr int kRewardSchemaVersion = 1;
/// Largest encoder history h a model file may ask for: the mean of the last h predictions, 100 s
/// of cycles at 10 Hz.
inline constexpr int kMaxEncoderHistory = 1000;

/// What a model file says about itself (its metadata, docs/reward-models.md).
struct RewardModelInfo {
  std::string path;
  std::string model;   ///< "linear", "situation", "mixture" or "encoder"
  std::string method;  ///< the training method, e.g. "pidirl"
  std::string run_id;
  std::string dse_version;
  std::vector<std::string> trained_scenarios;
  int trained_policies{0};  ///< policies per cycle of the training buffer (0: unknown)
  /// The training buffer's acceleration sampling (PlannerParams vehicle.sample_jerk_mps3 and
  /// tree.accel_concentration; 0: unknown).
  double trained_sample_jerk_mps3{0.0};
  double trained_accel_concentration{0.0};
  std::string architecture;  ///< encoder: "conv" or "set"
  int subset{0};             ///< encoder: K
  int history{1};            ///< encoder: h
  std::string runtime;       ///< encoder: the EncoderRuntime's name ("torchscript", "aoti")
};

/// What the model may use about the cycle it gives weights for.
struct RewardContext {
  int situation{1};  ///< the situation label at the cycle's route position (1..4)
};

/// A reward model. Not thread-safe; one per planner.
class RewardModel {
 public:
  virtual ~RewardModel() = default;
  const RewardModelInfo& info() const { return info_; }

  /// Clears the online state (a new drive).
  virtual void reset() {}
  /// Weights for the first cycle of a drive, before any policy set exists.
  virtual void initial_theta(const RewardContext& first, Eigen::Ref<Eigen::VectorXd> theta) = 0;
  /// True if the first cycle should be re-valued with the weights inferred from its own set
  /// (the encoder: a cycle without a predecessor uses its own policy set).
  virtual bool bootstraps() const { return false; }
  /// Weights for the next cycle from the policy set of the cycle just planned (its
  /// `optimal_index` is the policy the planner chose). Throws on failure (the caller falls
  /// back); may return weights that OnlineReward then rejects (non-finite, negative).
  virtual void infer(const PolicySet& set, const RewardContext& next,
                     Eigen::Ref<Eigen::VectorXd> theta) = 0;
  /// Throws std::invalid_argument if the model cannot run with a planner of `num_policies`.
  virtual void check_planner(int /*num_policies*/) const {}

 protected:
  RewardModelInfo info_;
};

/// theta for every cycle.
class LinearReward : public RewardModel {
 public:
  LinearReward(const Eigen::VectorXd& theta, RewardModelInfo info = {});
  void initial_theta(const RewardContext& first, Eigen::Ref<Eigen::VectorXd> theta) override;
  void infer(const PolicySet& set, const RewardContext& next,
             Eigen::Ref<Eigen::VectorXd> theta) override;

 private:
  Eigen::VectorXd theta_;
};

/// One theta per situation label 1..4 (row s - 1); labels outside 1..4 use row 0.
class SituationReward : public RewardModel {
 public:
  SituationReward(const RowMatrixXd& theta_by_situation, RewardModelInfo info = {});
  void initial_theta(const RewardContext& first, Eigen::Ref<Eigen::VectorXd> theta) override;
  void infer(const PolicySet& set, const RewardContext& next,
             Eigen::Ref<Eigen::VectorXd> theta) override;

 private:
  RowMatrixXd theta_;  // (4, 15)
};

/// PILIRL: theta_c (N, 15), priors psi (N), theta = sum_c beta_c theta_c, with beta from one of
/// two online rules (python/dse/irl/pilirl.py). "paper": after each cycle beta ∝ psi *
/// p(pi* | theta_c) over the valid policies; the first cycle and the one after a cycle without a
/// valid policy use beta = psi. "situation": beta = row s - 1 of psi_by_situation (4, N) for the
/// next cycle's online label s (psi outside 1..4); the policy set is not read.
class MixtureReward : public RewardModel {
 public:
  /// The paper's rule.
  MixtureReward(const RowMatrixXd& theta_c, const Eigen::VectorXd& psi, RewardModelInfo info = {});
  /// The situation rule: psi_by_situation (4, N), rows summing to 1.
  MixtureReward(const RowMatrixXd& theta_c, const Eigen::VectorXd& psi,
                const RowMatrixXd& psi_by_situation, RewardModelInfo info = {});
  void reset() override;
  void initial_theta(const RewardContext& first, Eigen::Ref<Eigen::VectorXd> theta) override;
  void infer(const PolicySet& set, const RewardContext& next,
             Eigen::Ref<Eigen::VectorXd> theta) override;
  const Eigen::VectorXd& beta() const { return beta_; }
  bool by_situation() const { return psi_by_situation_.rows() > 0; }

 private:
  void situation_beta(int situation);  // beta = the prior of that label (no allocation)
  RowMatrixXd theta_c_;
  RowMatrixXd psi_by_situation_;  // (4, N) with the situation rule, else empty
  Eigen::VectorXd psi_, log_psi_, beta_, lse_, best_;
};

/// The network of an encoder: K policies' raw features (K, 15), actions (K, 8) and valid mask
/// (K) in, the raw theta for the next cycle out. Implemented per runtime.
class EncoderRuntime {
 public:
  virtual ~EncoderRuntime() = default;
  virtual std::string name() const = 0;
  /// Writes `out.size()` values (15 when the network is well-formed; the caller checks).
  /// Throws on failure.
  virtual void run(const float* features, const float* actions, const uint8_t* valid, int k,
                   std::vector<float>& out) = 0;
};

/// PIDIRL: gathers the stride subset of K policies (every (P / K)-th in sampler order, from 0),
/// runs the network, and smooths: theta = the mean of the last h good predictions.
class EncoderReward : public RewardModel {
 public:
  /// `fallback` is the first cycle's theta before a prediction exists.
  EncoderReward(std::unique_ptr<EncoderRuntime> runtime, const Eigen::VectorXd& fallback,
                RewardModelInfo info);
  void reset() override;
  void initial_theta(const RewardContext& first, Eigen::Ref<Eigen::VectorXd> theta) override;
  bool bootstraps() const override { return true; }
  void infer(const PolicySet& set, const RewardContext& next,
             Eigen::Ref<Eigen::VectorXd> theta) override;
  void check_planner(int num_policies) const override;

 private:
  std::unique_ptr<EncoderRuntime> runtime_;
  Eigen::VectorXd fallback_;
  std::vector<float> features_, actions_, out_;
  std::vector<uint8_t> valid_;
  RowMatrixXd history_;  // (h, 15) ring of good predictions
  int count_{0}, next_{0};
};

/// Parses and validates the metadata object of a model file (JSON text); throws
/// std::invalid_argument "<path>: <field> ..." for a wrong kind, schema version, model or
/// feature order.
RewardModelInfo parse_reward_meta(const std::string& json_text, const std::string& path);

/// Loads a JSON model ("linear", "situation" or "mixture"); throws std::invalid_argument naming
/// the file and the field.
std::unique_ptr<RewardModel> load_json_reward_model(const std::string& path);

/// The situation label of the scenario segment containing route arc length s (0 if none).
int situation_at(const std::vector<Segment>& segments, double s_m);

enum class RewardStatus : int {
  kOk = 0,        ///< the model's weights
  kFallback = 1,  ///< the model failed this cycle: the last good weights (or the fallback)
};
const char* to_string(RewardStatus status);

/// A reward model in the real-time loop: never throws from `start` / `next`; a failure
/// (exception, wrong size, non-finite or negative weight) keeps the last good theta (the
/// configured fallback before the first), is counted and its message kept. The fallback itself
/// is passed on as given: if it is unusable, the planner reports kInvalidInput and the closed
/// loop brakes.
class OnlineReward {
 public:
  OnlineReward(std::unique_ptr<RewardModel> model, const Eigen::VectorXd& fallback);

  RewardModel& model() { return *model_; }
  const RewardModel& model() const { return *model_; }
  /// Resets the model; returns the first cycle's theta.
  const Eigen::VectorXd& start(const RewardContext& first);
  /// Infers the next cycle's theta from the cycle just planned.
  const Eigen::VectorXd& next(const PolicySet& set, const RewardContext& next);
  const Eigen::VectorXd& theta() const { return theta_; }
  RewardStatus status() const { return status_; }
  double inference_ms() const { return inference_ms_; }
  int failures() const { return failures_; }
  int inferences() const { return inferences_; }
  const std::string& last_error() const { return last_error_; }

 private:
  void accept_or_fall_back(bool ok, const std::string& error);
  std::unique_ptr<RewardModel> model_;
  Eigen::VectorXd fallback_, theta_, candidate_;
  RewardStatus status_{RewardStatus::kOk};
  double inference_ms_{0.0};
  int failures_{0}, inferences_{0};
  bool has_good_{false};
  std::string last_error_;
};

/// The weights of `n` consecutive recorded cycles of one drive, as the closed loop gives them.
struct OnlineReplay {
  RowMatrixXd theta;                 ///< (n, 15) the weights each cycle plans with
  std::vector<RewardStatus> status;  ///< (n) of the inference that produced each row
  std::vector<int> optimal_index;    ///< (n) the policy each cycle's weights choose (-1: none)
};

/// Runs the recorded policy sets of `n` consecutive cycles of one drive through `reward` with
/// the closed loop's online semantics (docs/reward-models.md; what dse-infer computes): starts
/// the drive, picks each cycle's optimal policy under its weights as the planner does (argmax of
/// -theta . f over the valid policies, the first on ties), and infers the next cycle's weights
/// from that set; a bootstrapping model (the encoder) re-values the first cycle with the weights
/// inferred from its own set. `features` (n P, 15) and `actions` (n P, 8) float32, cycle-major
/// with `num_policies` = P policies a cycle; `valid` (n P) 1 valid, 0 invalid; `situation` (n)
/// the label of each cycle. Throws std::invalid_argument for inconsistent sizes or a P the model
/// cannot run with; a failed inference falls back as in OnlineReward and is counted there.
OnlineReplay replay_online(OnlineReward& reward, int num_policies,
                           const Eigen::Ref<const RowMatrixXf>& features,
                           const Eigen::Ref<const RowMatrixXf>& actions,
                           const Eigen::Ref<const Eigen::Matrix<uint8_t, Eigen::Dynamic, 1>>& valid,
                           const Eigen::Ref<const Eigen::VectorXi>& situation);

}  // namespace dse
