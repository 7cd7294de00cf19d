#include "dse/reward_loader.hpp"

#include <algorithm>
#include <cctype>
#include <sstream>
#include <stdexcept>

#include "dse/features.hpp"
#include "dse/json_file.hpp"
#include "dse/zip_archive.hpp"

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
                                ": an encoder archive (TorchScript or AOTInductor), but this dse "
                                "was built without libtorch (no torch in the Python that built "
                                "it: install torch==2.13.0 there and rebuild with "
                                "DSE_WITH_TORCH=ON)");
  }
  const std::vector<std::string> members = check_zip_archive(path, "reward model " + path);
  const bool aoti = std::any_of(members.begin(), members.end(), [](const std::string& name) {
    return name.find("/data/aotinductor/") != std::string::npos;
  });
  Eigen::VectorXd fallback = options.fallback;
  if (fallback.size() == 0) {
    const auto d = default_theta();
    fallback = Eigen::Map<const Eigen::VectorXd>(d.data(), kNumFeatures);
  }
  RewardModelInfo info;
  auto runtime = aoti ? load_aoti_runtime(path, options.inference_threads, &info)
                      : load_torchscript_runtime(path, options.inference_threads, &info);
  return std::make_unique<EncoderReward>(std::move(runtime), fallback, info);
}

std::string cpu_isa_problem(const std::string& isa) {
  std::istringstream names(isa);
  std::string name;
  std::string missing;
  while (names >> name) {
    for (char& c : name) c = static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
    if (name == "INVALID_VEC_ISA") continue;  // scalar kernels
#if defined(__x86_64__) || defined(__i386__)
    __builtin_cpu_init();
    auto need = [&missing](bool has, const char* flag) {
      if (!has) missing += std::string(missing.empty() ? "" : ", ") + flag;
    };
    if (name == "AVX2") {
      need(__builtin_cpu_supports("avx2"), "avx2");
      need(__builtin_cpu_supports("fma"), "fma");
      continue;
    }
    if (name == "AVX512") {
      need(__builtin_cpu_supports("avx512f"), "avx512f");
      need(__builtin_cpu_supports("avx512bw"), "avx512bw");
      need(__builtin_cpu_supports("avx512vl"), "avx512vl");
      need(__builtin_cpu_supports("avx512dq"), "avx512dq");
      continue;
    }
    if (name == "AVX512_VNNI") {
      need(__builtin_cpu_supports("avx512vnni"), "avx512vnni");
      continue;
    }
    if (name == "AMX_TILE") {
      need(__builtin_cpu_supports("amx-tile"), "amx-tile");
      continue;
    }
#endif
    return "compiled for the instruction set \"" + isa + "\" (" + name +
           " is not one dse can check on this CPU); export it again on a machine like this one";
  }
  if (missing.empty()) return "";
  return "compiled for the instruction set \"" + isa + "\", but this CPU lacks " + missing +
         "; export it again (dse export --format aoti) on a machine like this one";
}

void check_encoder_runtime(EncoderRuntime& runtime, int k, const std::string& path) {
  const size_t n = static_cast<size_t>(k);
  std::vector<float> f(n * kNumFeatures, 0.0f), a(n * kNumActions, 0.0f), out;
  std::vector<uint8_t> v(n, 1);
  for (int i = 0; i < 3; ++i) {
    try {
      runtime.run(f.data(), a.data(), v.data(), k, out);
    } catch (const std::exception& e) {
      throw std::invalid_argument("reward model " + path + ": " + e.what());
    }
    if (out.size() != static_cast<size_t>(kNumFeatures)) {
      throw std::invalid_argument("reward model " + path + ": encoder output has " +
                                  std::to_string(out.size()) + " values, expected " +
                                  std::to_string(kNumFeatures));
    }
  }
}

#ifndef DSE_WITH_TORCH
bool torchscript_available() { return false; }

std::unique_ptr<EncoderRuntime> load_torchscript_runtime(const std::string& path, int,
                                                         RewardModelInfo*) {
  throw std::invalid_argument("reward model " + path + ": this dse was built without libtorch");
}

std::unique_ptr<EncoderRuntime> load_aoti_runtime(const std::string& path, int, RewardModelInfo*) {
  throw std::invalid_argument("reward model " + path + ": this dse was built without libtorch");
}
#endif

}  // namespace dse
