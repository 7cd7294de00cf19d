// Loading a reward model file of any kind (docs/reward-models.md): JSON models directly, encoder
// files through a runtime of this build's libtorch: TorchScript archives (.pt) and AOTInductor
// packages (.pt2), told apart by their contents. Kept apart from reward_model.hpp so that the
// core library (and the Python extension) never links libtorch.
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

/// Loads `path`: a zip file is an encoder (every member's CRC-32 checked first,
/// check_zip_archive), an AOTInductor package when it holds data/aotinductor/, else a
/// TorchScript archive, and becomes an EncoderReward; anything else is read as a JSON model.
/// Checks the schema, the feature order and, for an encoder, runs it on an all-zero input to
/// check the output shape. Throws std::invalid_argument naming the file and the problem
/// (missing, truncated, damaged, wrong version, wrong shape, wrong CPU, ...).
std::unique_ptr<RewardModel> load_reward_model(const std::string& path,
                                               const RewardLoadOptions& options = {});

/// True when this build can load encoders (TorchScript and AOTInductor: it has libtorch).
bool torchscript_available();

/// Empty when this CPU runs kernels compiled for the AOTInductor instruction set `isa` (the
/// package's AOTI_CPU_ISA: "", "AVX2", "AVX512", "AVX512 AVX512_VNNI", ... ; names separated
/// by spaces), else why not ("compiled for AVX512 ...; this CPU lacks avx512bw").
std::string cpu_isa_problem(const std::string& isa);

/// Runs a freshly loaded runtime three times on an all-zero input of `k` policies (the warm-up
/// of a runtime that optimises on its first calls) and checks it gives 15 values; throws
/// std::invalid_argument "reward model <path>: ..." otherwise.
void check_encoder_runtime(EncoderRuntime& runtime, int k, const std::string& path);

/// The TorchScript runtime of an encoder archive and its metadata (`dse_meta.json`). Throws
/// std::invalid_argument as load_reward_model(). Only in builds with libtorch.
std::unique_ptr<EncoderRuntime> load_torchscript_runtime(const std::string& path,
                                                         int inference_threads,
                                                         RewardModelInfo* info);

/// The AOTInductor runtime of an encoder package (`dse export --format aoti`) and its metadata
/// (the package metadata `dse_meta.json`), refused before its library is opened when this CPU
/// lacks the package's instruction set. Only in builds with libtorch.
std::unique_ptr<EncoderRuntime> load_aoti_runtime(const std::string& path, int inference_threads,
                                                  RewardModelInfo* info);

}  // namespace dse
