// A whole-archive check of the zip files that hold encoders (TorchScript .pt, AOTInductor .pt2)
// before libtorch reads them: torch::jit::load reads with miniz's CRC checks off, and an
// AOTInductor package holds a shared library that is loaded and run. A flipped bit must be a
// message naming the file and the member, not a wrong weight or a crash.
#pragma once

#include <string>
#include <vector>

namespace dse {

/// Checks that `path` is a whole zip archive (end record, zip64 records where used, the central
/// directory, every local header) and that every member's data, stored or deflated, matches its
/// CRC-32 and sizes. Returns the member names in central-directory order. Throws
/// std::invalid_argument "<where> is damaged: <what>" (`where` empty: `path`).
std::vector<std::string> check_zip_archive(const std::string& path, const std::string& where = "");

}  // namespace dse
