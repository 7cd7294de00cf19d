#include "dse/reward_loader.hpp"

#include <stdexcept>

#include "dse/features.hpp"
#include "dse/json_file.hpp"

namespace dse {

namespace {

bool is_zip(const std::string& path) {
  // Refuses a directory and an empty file by name.
  return read_file_bytes(path, "reward model " + path).compare(0, 4, "PK\x03\x04") == 0;
}

}  // namespace

std::unique_ptr<RewardModel> load_reward_model(const std::string& path,
                                               const RewardLoadOptions& options) {
  if (!is_zip(path)) return load_json_reward_model(path);
  if (!torchscript_available()) {
    throw std::invalid_argument("reward model " + path +
                                ": a TorchScript encoder, but this dse was built without libtorch "
                                "(no torch in the Python that built it: install torch==2.13.0 "
                                "there and rebuild with DSE_WITH_TORCH=ON)");
  }
  Eigen::VectorXd fallback = options.fallback;
  if (fallback.size() == 0) {
    const auto d = default_theta();
    fallback = Eigen::Map<const Eigen::VectorXd>(d.data(), kNumFeatures);
  }
  RewardModelInfo info;
  auto runtime = load_torchscript_runtime(path, options.inference_threads, &info);
  return std::make_unique<EncoderReward>(std::move(runtime), fallback, info);
}

#ifndef DSE_WITH_TORCH
bool torchscript_available() { return false; }

std::unique_ptr<EncoderRuntime> load_torchscript_runtime(const std::string& path, int,
                                                         RewardModelInfo*) {
  throw std::invalid_argument("reward model " + path + ": this dse was built without libtorch");
}
#endif

}  // namespace dse
