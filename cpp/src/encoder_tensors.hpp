// The tensors of the two libtorch encoder runtimes (torchscript_runtime.cpp, aoti_runtime.cpp):
// one policy set of K policies copied into tensors allocated once at load, and the [1, 15]
// theta read back. Internal: included by those two files only (they are the ones with torch).
#pragma once

#include <ATen/ATen.h>

#include <algorithm>
#include <cstdint>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "dse/types.hpp"

namespace dse {

struct EncoderTensors {
  at::Tensor features, actions, valid;  // (1, K, 15) float, (1, K, 8) float, (1, K) bool

  explicit EncoderTensors(int k)
      : features(at::zeros({1, k, kNumFeatures}, at::kFloat)),
        actions(at::zeros({1, k, kNumActions}, at::kFloat)),
        valid(at::zeros({1, k}, at::kBool)) {}

  void fill(const float* f, const float* a, const uint8_t* v, int k, const std::string& runtime) {
    if (k != features.size(1)) throw std::invalid_argument(runtime + ": wrong K");
    std::copy(f, f + static_cast<size_t>(k) * kNumFeatures, features.data_ptr<float>());
    std::copy(a, a + static_cast<size_t>(k) * kNumActions, actions.data_ptr<float>());
    bool* out = valid.data_ptr<bool>();
    for (int i = 0; i < k; ++i) out[i] = v[i] != 0;
  }
};

/// The values of the network's output, which must have shape [1, N] (N = 15 when well-formed;
/// the caller checks N); throws std::runtime_error naming the shape otherwise.
inline void read_theta(const at::Tensor& result, std::vector<float>& out) {
  const at::Tensor theta = result.to(at::kFloat).contiguous();
  if (theta.dim() != 2 || theta.size(0) != 1) {
    std::ostringstream ss;
    ss << theta.sizes();
    throw std::runtime_error("encoder output has shape " + ss.str() + ", expected [1, 15]");
  }
  const float* p = theta.data_ptr<float>();
  out.assign(p, p + theta.numel());
}

}  // namespace dse
