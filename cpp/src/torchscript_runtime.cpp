// The TorchScript runtime of an encoder (libtorch); aoti_runtime.cpp is the other one. Only the
// two runtimes include torch: another runtime replaces them by implementing EncoderRuntime.
#include <ATen/Parallel.h>
#include <torch/script.h>

#include <mutex>
#include <stdexcept>

#include "dse/reward_loader.hpp"
#include "encoder_tensors.hpp"

namespace dse {

namespace {

constexpr const char* kMetaFile = "dse_meta.json";

class TorchScriptRuntime : public EncoderRuntime {
 public:
  TorchScriptRuntime(torch::jit::Module module, int k) : module_(std::move(module)), in_(k) {
    inputs_ = {in_.features, in_.actions, in_.valid};
  }
  std::string name() const override { return "torchscript"; }

  void run(const float* features, const float* actions, const uint8_t* valid, int k,
           std::vector<float>& out) override {
    in_.fill(features, actions, valid, k, "TorchScriptRuntime");
    at::Tensor theta;
    try {
      c10::InferenceMode guard;
      const c10::IValue result = module_.forward(inputs_);
      if (!result.isTensor()) {
        throw std::runtime_error("encoder forward() returned " + result.tagKind() +
                                 ", expected a tensor of shape [1, 15]");
      }
      theta = result.toTensor();
    } catch (const c10::Error& e) {
      throw std::runtime_error(std::string("encoder forward() failed: ") +
                               e.what_without_backtrace());
    }
    read_theta(theta, out);
  }

 private:
  torch::jit::Module module_;
  EncoderTensors in_;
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
  check_encoder_runtime(*runtime, info->subset, path);
  return runtime;
}

}  // namespace dse
