// libFuzzer target: the JSON reward-model loader (load_json_reward_model: linear, situation,
// mixture). The input is written to a file the loader reads, as dse-plan --reward does. Any
// input must load or be refused with std::invalid_argument; a loaded model must give a finite
// theta >= 0 for an empty cycle.
#include <unistd.h>

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <fstream>
#include <stdexcept>
#include <string>

#include "dse/reward_model.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const std::string path = "/tmp/dse_fuzz_reward_" + std::to_string(getpid()) + ".json";
  {
    std::ofstream out(path, std::ios::binary | std::ios::trunc);
    out.write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
  }
  try {
    auto model = dse::load_json_reward_model(path);
    dse::OnlineReward reward(std::move(model), Eigen::VectorXd::Ones(dse::kNumFeatures));
    const Eigen::VectorXd& theta = reward.start({});
    for (int i = 0; i < theta.size(); ++i) {
      if (!std::isfinite(theta[i]) || theta[i] < 0.0) __builtin_trap();
    }
  } catch (const std::invalid_argument&) {
  }
  return 0;
}
