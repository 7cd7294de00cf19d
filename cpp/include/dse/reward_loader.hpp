// Loading a reward model file of any kind (docs/reward-models.md): JSON models directly, encoder
// archives through the TorchScript runtime when this build has libtorch. Kept apart from
// reward_model.hpp so that the core library (and the Python extension) never links libtorch.
#pragma once

#include <Eigen/Core>
#include <memory>
#include <string>

#include "dse/reward_model.hpp"

namespace dse {

struct RewardLoadOptions {
  Eigen::VectorXd fallback;  ///< the encoder's first-cycle theta; empty: default_theta()
  int inference_threads{1};  ///< libtorch intra-op threads (it shares the cores with the planner)
};

/// Loads `path`: a TorchScript archive (a zip file) becomes an EncoderReward, anything else is
/// read as a JSON model. Checks the schema, the feature order and, for an encoder, runs it once
/// on an all-zero input to check the output shape. Throws std::invalid_argument naming the file
/// and the problem (missing, truncated, wrong version, wrong shape, ...).
std::unique_ptr<RewardModel> load_reward_model(const std::string& path,
                                               const RewardLoadOptions& options = {});

/// True when this build can load TorchScript encoders.
bool torchscript_available();

/// The TorchScript runtime of an encoder archive and its metadata (`dse_meta.json`). Throws
/// std::invalid_argument as load_reward_model(). Only in builds with libtorch.
std::unique_ptr<EncoderRuntime> load_torchscript_runtime(const std::string& path,
                                                         int inference_threads,
                                                         RewardModelInfo* info);

}  // namespace dse
