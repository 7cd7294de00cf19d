// The AOTInductor runtime of an encoder (`dse export --format aoti`, a .pt2 package): the
// network compiled ahead of time by torch._inductor into a shared library, run through
// torch::inductor::AOTIModelPackageLoader. The second EncoderRuntime beside TorchScript.
#include <ATen/Parallel.h>
#include <torch/csrc/inductor/aoti_package/model_package_loader.h>

#include <cstdlib>
#include <stdexcept>

#include "dse/reward_loader.hpp"
#include "encoder_tensors.hpp"

namespace dse {

namespace {

constexpr const char* kMetaKey = "dse_meta.json";

class AotiRuntime : public EncoderRuntime {
 public:
  AotiRuntime(std::unique_ptr<torch::inductor::AOTIModelPackageLoader> loader, int k)
      : loader_(std::move(loader)), in_(k) {}
  std::string name() const override { return "aoti"; }

  void run(const float* features, const float* actions, const uint8_t* valid, int k,
           std::vector<float>& out) override {
    in_.fill(features, actions, valid, k, "AotiRuntime");
    std::vector<at::Tensor> result;
    try {
      c10::InferenceMode guard;
      result = loader_->run({in_.features, in_.actions, in_.valid});
    } catch (const c10::Error& e) {
      throw std::runtime_error(std::string("encoder run failed: ") + e.what_without_backtrace());
    }
    if (result.size() != 1) {
      throw std::runtime_error("encoder returned " + std::to_string(result.size()) +
                               " outputs, expected one tensor of shape [1, 15]");
    }
    read_theta(result[0], out);
  }

 private:
  std::unique_ptr<torch::inductor::AOTIModelPackageLoader> loader_;
  EncoderTensors in_;
};

}  // namespace

std::unique_ptr<EncoderRuntime> load_aoti_runtime(const std::string& path, int inference_threads,
                                                  RewardModelInfo* info) {
  if (inference_threads < 1) {
    throw std::invalid_argument("reward model " + path + ": inference_threads must be >= 1");
  }
  at::set_num_threads(inference_threads);
  // The metadata first (read from the package's JSON, nothing loaded): the instruction set the
  // kernels were compiled for must run here before the shared library is opened.
  std::unordered_map<std::string, std::string> meta;
  try {
    meta = torch::inductor::AOTIModelPackageLoader::load_metadata_from_package(path, "model");
  } catch (const c10::Error& e) {
    throw std::invalid_argument("reward model " + path + ": not a readable AOTInductor package: " +
                                e.what_without_backtrace());
  }
  const auto isa = meta.find("AOTI_CPU_ISA");
  const std::string problem = cpu_isa_problem(isa == meta.end() ? "" : isa->second);
  if (!problem.empty()) throw std::invalid_argument("reward model " + path + ": " + problem);
  const auto dse_meta = meta.find(kMetaKey);
  if (dse_meta == meta.end() || dse_meta->second.empty()) {
    throw std::invalid_argument("reward model " + path + ": the package has no " +
                                std::string(kMetaKey) +
                                " (export it with `dse export --format aoti`)");
  }
  *info = parse_reward_meta(dse_meta->second, path);
  if (info->model != "encoder") {
    throw std::invalid_argument("reward model " + path +
                                ": an AOTInductor package must hold an encoder, its metadata "
                                "says \"" +
                                info->model + "\"");
  }
  // The compiled kernels check their input shapes only under AOTI_RUNTIME_CHECK_INPUTS (else a
  // wrong K reads out of bounds): on unless the user set it. The warm-up below then refuses a
  // package whose metadata K is not the one it was compiled for.
  setenv("AOTI_RUNTIME_CHECK_INPUTS", "1", /*overwrite=*/0);
  std::unique_ptr<torch::inductor::AOTIModelPackageLoader> loader;
  try {
    loader = std::make_unique<torch::inductor::AOTIModelPackageLoader>(
        path, "model", /*run_single_threaded=*/false, /*num_runners=*/1, /*device_index=*/-1);
  } catch (const c10::Error& e) {
    throw std::invalid_argument(
        "reward model " + path +
        ": the AOTInductor package does not load: " + e.what_without_backtrace());
  }
  auto runtime = std::make_unique<AotiRuntime>(std::move(loader), info->subset);
  check_encoder_runtime(*runtime, info->subset, path);
  return runtime;
}

}  // namespace dse
