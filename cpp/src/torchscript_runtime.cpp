// The TorchScript runtime of an encoder (libtorch). The only file that includes torch: another
// runtime replaces it by implementing EncoderRuntime.
#include <ATen/Parallel.h>
#include <torch/script.h>

#include <mutex>
#include <sstream>
#include <stdexcept>

#include "dse/reward_loader.hpp"

namespace dse {

namespace {

constexpr const char* kMetaFile = "dse_meta.json";

std::string shape_of(const at::Tensor& t) {
  std::ostringstream ss;
  ss << t.sizes();
  return ss.str();
}

class TorchScriptRuntime : public EncoderRuntime {
 public:
  TorchScriptRuntime(torch::jit::Module module, int k) : module_(std::move(module)) {
    features_ = torch::zeros({1, k, kNumFeatures});
    actions_ = torch::zeros({1, k, kNumActions});
    valid_ = torch::zeros({1, k}, torch::kBool);
    inputs_ = {features_, actions_, valid_};
  }
  std::string name() const override { return "torchscript"; }

  void run(const float* features, const float* actions, const uint8_t* valid, int k,
           std::vector<float>& out) override {
    if (k != features_.size(1)) throw std::invalid_argument("TorchScriptRuntime: wrong K");
    std::copy(features, features + static_cast<size_t>(k) * kNumFeatures,
              features_.data_ptr<float>());
    std::copy(actions, actions + static_cast<size_t>(k) * kNumActions, actions_.data_ptr<float>());
    bool* v = valid_.data_ptr<bool>();
    for (int i = 0; i < k; ++i) v[i] = valid[i] != 0;
    at::Tensor theta;
    try {
      c10::InferenceMode guard;
      const c10::IValue result = module_.forward(inputs_);
      if (!result.isTensor()) {
        throw std::runtime_error("encoder forward() returned " + result.tagKind() +
                                 ", expected a tensor of shape [1, 15]");
      }
      theta = result.toTensor().to(torch::kFloat).contiguous();
    } catch (const c10::Error& e) {
      throw std::runtime_error(std::string("encoder forward() failed: ") +
                               e.what_without_backtrace());
    }
    if (theta.dim() != 2 || theta.size(0) != 1) {
      throw std::runtime_error("encoder output has shape " + shape_of(theta) +
                               ", expected [1, 15]");
    }
    const float* p = theta.data_ptr<float>();
    out.assign(p, p + theta.numel());
  }

 private:
  torch::jit::Module module_;
  at::Tensor features_, actions_, valid_;
  std::vector<c10::IValue> inputs_;
};

}  // namespace

bool torchscript_available() { return true; }

std::unique_ptr<EncoderRuntime> load_torchscript_runtime(const std::string& path,
                                                         int inference_threads,
                                                         RewardModelInfo* info) {
  if (inference_threads < 1) {
    throw std::invalid_argument("reward model " + path + ": inference_threads must be >= 1");
  }
  // Intra-op threads: the encoder shares the cores with the planner's pool. The inter-op pool
  // can only be sized once per process.
  at::set_num_threads(inference_threads);
  static std::once_flag interop;
  std::call_once(interop, [] {
    try {
      at::set_num_interop_threads(1);
    } catch (const c10::Error&) {
    }
  });
  std::unordered_map<std::string, std::string> extra{{kMetaFile, ""}};
  torch::jit::Module module;
  try {
    module = torch::jit::load(path, c10::kCPU, extra);
  } catch (const c10::Error& e) {
    throw std::invalid_argument("reward model " + path +
                                ": not a readable TorchScript archive (truncated or corrupt?): " +
                                e.what_without_backtrace());
  }
  if (extra[kMetaFile].empty()) {
    throw std::invalid_argument("reward model " + path + ": the archive has no " +
                                std::string(kMetaFile) + " (export it with `dse export`)");
  }
  *info = parse_reward_meta(extra[kMetaFile], path);
  if (info->model != "encoder") {
    throw std::invalid_argument("reward model " + path + ": a TorchScript archive must hold an " +
                                "encoder, its metadata says \"" + info->model + "\"");
  }
  module.eval();
  auto runtime = std::make_unique<TorchScriptRuntime>(std::move(module), info->subset);
  // A check of the output shape, and the warm-up of TorchScript's profiling executor (its first
  // runs optimise the graph; they must not land in the first planning cycles).
  const size_t k = static_cast<size_t>(info->subset);
  std::vector<float> f(k * kNumFeatures, 0.0f), a(k * kNumActions, 0.0f), out;
  std::vector<uint8_t> v(k, 1);
  for (int i = 0; i < 3; ++i) {
    try {
      runtime->run(f.data(), a.data(), v.data(), static_cast<int>(k), out);
    } catch (const std::exception& e) {
      throw std::invalid_argument("reward model " + path + ": " + e.what());
    }
    if (out.size() != static_cast<size_t>(kNumFeatures)) {
      throw std::invalid_argument("reward model " + path + ": encoder output has " +
                                  std::to_string(out.size()) + " values, expected " +
                                  std::to_string(kNumFeatures));
    }
  }
  return runtime;
}

}  // namespace dse
