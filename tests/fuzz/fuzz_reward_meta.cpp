// libFuzzer target: the metadata reader of reward-model files (parse_reward_meta), the JSON
// object every model carries and the one a TorchScript encoder archive holds as dse_meta.json.
// Any input must parse or be refused with std::invalid_argument.
#include <cstddef>
#include <cstdint>
#include <stdexcept>
#include <string>

#include "dse/reward_model.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  try {
    const dse::RewardModelInfo info = dse::parse_reward_meta(text, "fuzz.json");
    (void)info;
  } catch (const std::invalid_argument&) {
  }
  return 0;
}
