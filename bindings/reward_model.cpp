// Learned rewards (reward_model.hpp): the JSON models of `dse export` and OnlineReward. Only the
// torch-free part: this extension never links libtorch, so an encoder archive is refused with a
// message naming dse-plan / dse-infer, which load it through reward_loader.hpp.
#include "dse/reward_model.hpp"

#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/stl.h>

#include <algorithm>

#include "common.hpp"

namespace py = pybind11;
using namespace dse;
using dse::bindings::as_array;
using dse::bindings::as_mask;
using dse::bindings::require_finite;

namespace {

Eigen::VectorXd fallback_theta(const py::handle& fallback) {
  if (fallback.is_none()) {
    const auto d = default_theta();
    return Eigen::Map<const Eigen::VectorXd>(d.data(), kNumFeatures);
  }
  const auto arr = as_array(fallback, "OnlineReward()", "fallback", {kNumFeatures});
  require_finite(arr, "OnlineReward()", "fallback");
  return Eigen::Map<const Eigen::VectorXd>(arr.data(), kNumFeatures);
}

std::string info_repr(const RewardModelInfo& i) {
  return "RewardModelInfo(model=\"" + i.model + "\", method=\"" + i.method + "\", run_id=\"" +
         i.run_id + "\", path=\"" + i.path + "\")";
}

// Raises ValueError naming the first non-finite feature of a valid policy (invalid policies are
// masked by every model, so their features may be anything).
void require_finite_valid(const float* features, const uint8_t* valid, py::ssize_t n,
                          py::ssize_t p_count) {
  for (py::ssize_t k = 0; k < n; ++k) {
    for (py::ssize_t p = 0; p < p_count; ++p) {
      if (!valid[k * p_count + p]) continue;
      const float* f = features + (k * p_count + p) * kNumFeatures;
      for (int j = 0; j < kNumFeatures; ++j) {
        if (!std::isfinite(f[j])) {
          throw py::value_error("replay_online(): features of valid policies must be finite, got " +
                                format_value(f[j]) + " at [" + std::to_string(k) + ", " +
                                std::to_string(p) + ", " + std::to_string(j) + "] (" +
                                feature_names()[j] + ")");
        }
      }
    }
  }
}

}  // namespace

void init_reward_model(py::module_& m) {
  m.attr("REWARD_SCHEMA_VERSION") = kRewardSchemaVersion;

  py::class_<RewardModelInfo>(m, "RewardModelInfo",
                              "What a model file says about itself (docs/reward-models.md).")
      .def_readonly("path", &RewardModelInfo::path)
      .def_readonly("model", &RewardModelInfo::model,
                    "\"linear\", \"situation\", \"mixture\" or \"encoder\"")
      .def_readonly("method", &RewardModelInfo::method, "the training method, e.g. \"pilirl\"")
      .def_readonly("run_id", &RewardModelInfo::run_id)
      .def_readonly("dse_version", &RewardModelInfo::dse_version)
      .def_readonly("trained_scenarios", &RewardModelInfo::trained_scenarios)
      .def_readonly("trained_policies", &RewardModelInfo::trained_policies,
                    "policies per cycle of the training buffer (0: unknown)")
      .def_readonly("trained_sample_jerk_mps3", &RewardModelInfo::trained_sample_jerk_mps3,
                    "the training buffer's sample_jerk_mps3 (0: unknown)")
      .def_readonly("trained_accel_concentration", &RewardModelInfo::trained_accel_concentration,
                    "the training buffer's accel_concentration (0: unknown)")
      .def_readonly("architecture", &RewardModelInfo::architecture, "encoder: \"conv\" or \"set\"")
      .def_readonly("subset", &RewardModelInfo::subset, "encoder: K")
      .def_readonly("history", &RewardModelInfo::history, "encoder: h")
      .def("__repr__", &info_repr);

  py::class_<RewardContext>(m, "RewardContext",
                            "What a model may use about the cycle it gives weights for.")
      .def(py::init([](int situation) { return RewardContext{situation}; }),
           py::arg("situation") = 1)
      .def_readwrite("situation", &RewardContext::situation,
                     "the situation label at the cycle's route position (1..4)")
      .def("__repr__", [](const RewardContext& c) {
        return "RewardContext(situation=" + std::to_string(c.situation) + ")";
      });

  py::enum_<RewardStatus>(m, "RewardStatus", "Where a cycle's weights came from.")
      .value("OK", RewardStatus::kOk, "the model's weights")
      .value("FALLBACK", RewardStatus::kFallback,
             "the model failed: the last good weights (or the fallback)");

  // Not constructible from Python: models come from files (load_json_reward_model) or live in
  // an OnlineReward. Methods return copies of the weights.
  py::class_<RewardModel>(m, "RewardModel",
                          "A reward model: the weights theta for the next planning cycle from the "
                          "cycle just planned. Not thread-safe.")
      .def_property_readonly(
          "info", [](const RewardModel& r) { return r.info(); }, "the file's metadata (a copy)")
      .def("reset", &RewardModel::reset, "Clears the online state (a new drive).")
      .def(
          "initial_theta",
          [](RewardModel& r, const RewardContext& first) {
            Eigen::VectorXd theta(kNumFeatures);
            r.initial_theta(first, theta);
            return theta;
          },
          py::arg("first"), "Weights (15,) for the first cycle of a drive, before any policy set.")
      .def(
          "infer",
          [](RewardModel& r, const PolicySet& set, const RewardContext& next) {
            Eigen::VectorXd theta(kNumFeatures);
            r.infer(set, next, theta);
            return theta;
          },
          py::arg("set"), py::arg("next"),
          "Weights (15,) for the next cycle from the set just planned (its optimal_index is the "
          "policy chosen). Raises on failure; unchecked (OnlineReward validates).")
      .def("bootstraps", &RewardModel::bootstraps,
           "True if the first cycle is re-valued with the weights inferred from its own set.")
      .def("check_planner", &RewardModel::check_planner, py::arg("num_policies"),
           "Raises ValueError if the model cannot run with a planner of num_policies.");

  py::class_<LinearReward, RewardModel>(m, "LinearReward", "PIIRL: one theta for every cycle.");
  py::class_<SituationReward, RewardModel>(
      m, "SituationReward", "Per-situation PIIRL: theta of the cycle's situation label 1..4.");
  py::class_<MixtureReward, RewardModel>(
      m, "MixtureReward",
      "PILIRL: theta = sum_c beta_c theta_c with beta from the previous cycle's optimal policy.")
      .def_property_readonly(
          "beta", [](const MixtureReward& r) { return Eigen::VectorXd(r.beta()); },
          "the current cluster mixture (N,) (a copy)");

  m.def("load_json_reward_model", &load_json_reward_model, py::arg("path"),
        "Loads a JSON reward model (\"linear\", \"situation\" or \"mixture\") from path. Raises "
        "ValueError naming the file and the field; a TorchScript encoder is refused (this "
        "extension has no libtorch: drive it with dse-plan --reward or dse-infer).");

  py::class_<OnlineReward>(m, "OnlineReward",
                           "A reward model in the real-time loop: start / next never raise; a "
                           "failed inference keeps the last good theta (the fallback before the "
                           "first), is counted and its message kept.")
      .def(py::init([](const std::string& path, const py::handle& fallback) {
             return std::make_unique<OnlineReward>(load_json_reward_model(path),
                                                   fallback_theta(fallback));
           }),
           py::arg("path"), py::arg("fallback") = py::none(),
           "Loads the JSON model at path (load_json_reward_model); fallback: (15,) finite "
           "weights until the first good inference (default: default_theta()).")
      // The model is owned by the OnlineReward: reference_internal keeps the OnlineReward alive
      // as long as Python holds the model.
      .def_property_readonly(
          "model", [](OnlineReward& r) -> RewardModel& { return r.model(); },
          py::return_value_policy::reference_internal, "the wrapped model")
      .def(
          "start",
          [](OnlineReward& r, const RewardContext& first) {
            return Eigen::VectorXd(r.start(first));
          },
          py::arg("first"), "Resets the model; returns the first cycle's theta (15,).")
      .def(
          "next",
          [](OnlineReward& r, const PolicySet& set, const RewardContext& next) {
            return Eigen::VectorXd(r.next(set, next));
          },
          py::arg("set"), py::arg("next"),
          "The next cycle's theta (15,) from the set just planned; never raises.")
      .def_property_readonly(
          "theta", [](const OnlineReward& r) { return Eigen::VectorXd(r.theta()); },
          "the current theta (15,) (a copy)")
      .def_property_readonly("status", &OnlineReward::status)
      .def_property_readonly("inference_ms", &OnlineReward::inference_ms,
                             "wall time of the last next(), ms")
      .def_property_readonly("failures", &OnlineReward::failures)
      .def_property_readonly("inferences", &OnlineReward::inferences)
      .def_property_readonly("last_error", &OnlineReward::last_error)
      .def("__repr__", [](const OnlineReward& r) {
        return "OnlineReward(model=\"" + r.model().info().model +
               "\", status=" + to_string(r.status()) +
               ", inferences=" + std::to_string(r.inferences()) +
               ", failures=" + std::to_string(r.failures()) + ")";
      });

  m.def(
      "replay_online",
      [](OnlineReward& reward, const py::handle& features, const py::handle& actions,
         const py::handle& valid, const py::handle& situation) {
        const char* where = "replay_online()";
        const auto f = as_array<float>(features, where, "features", {-1, -1, kNumFeatures});
        const py::ssize_t n = f.shape(0), p_count = f.shape(1);
        const auto v = as_mask(valid, where, "valid", {n, p_count});
        require_finite_valid(f.data(), v.data(), n, p_count);
        py::array_t<float, py::array::c_style> a;
        if (actions.is_none()) {
          a = py::array_t<float, py::array::c_style>({n, p_count, py::ssize_t{kNumActions}});
          std::fill_n(a.mutable_data(), a.size(), 0.0f);
        } else {
          a = as_array<float>(actions, where, "actions", {n, p_count, kNumActions});
        }
        py::array_t<int, py::array::c_style> s;
        if (situation.is_none()) {
          s = py::array_t<int, py::array::c_style>(n);
          std::fill_n(s.mutable_data(), n, 1);
        } else {
          s = as_array<int>(situation, where, "situation", {n});
        }
        OnlineReplay out;
        {
          py::gil_scoped_release release;  // n cycles x P policies, all in C++
          out = replay_online(
              reward, static_cast<int>(p_count),
              Eigen::Map<const RowMatrixXf>(f.data(), n * p_count, kNumFeatures),
              Eigen::Map<const RowMatrixXf>(a.data(), n * p_count, kNumActions),
              Eigen::Map<const Eigen::Matrix<uint8_t, Eigen::Dynamic, 1>>(v.data(), n * p_count),
              Eigen::Map<const Eigen::VectorXi>(s.data(), n));
        }
        py::array_t<int> status(n), optimal(n);
        for (py::ssize_t k = 0; k < n; ++k) {
          status.mutable_at(k) = static_cast<int>(out.status[k]);
          optimal.mutable_at(k) = out.optimal_index[k];
        }
        py::dict d;
        d["theta"] = py::array_t<double>({n, py::ssize_t{kNumFeatures}}, out.theta.data());
        d["status"] = status;
        d["optimal_index"] = optimal;
        return d;
      },
      py::arg("reward"), py::arg("features"), py::arg("actions"), py::arg("valid"),
      py::arg("situation") = py::none(),
      "The weights reward gives n consecutive recorded cycles of one drive, with the closed "
      "loop's online semantics (docs/reward-models.md; what dse-infer computes): starts the "
      "drive, picks each cycle's optimal policy under its weights as the planner does and infers "
      "the next cycle's weights from it. features: (n, P, 15) float32; actions: (n, P, 8) float32 "
      "or None (zeros); valid: (n, P) bool; situation: (n,) labels or None (all 1). Returns "
      "{theta (n, 15) float64, status (n,) RewardStatus values, optimal_index (n,) (-1: no "
      "valid policy)}. Raises ValueError for bad shapes, non-finite features of valid policies, "
      "or a P the model cannot run with.");
}
