// Helpers shared by the kg_nn tests: fixture loading, prefix filtering, a fresh temp dir.
#pragma once

#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <filesystem>
#include <string>

#include "core/serialize.h"

namespace kg::test {

/// Entries of `m` whose key starts with `prefix`, with the prefix removed.
inline TensorMap with_prefix(const TensorMap& m, const std::string& prefix) {
  TensorMap out;
  for (const auto& [k, v] : m)
    if (k.rfind(prefix, 0) == 0) out.emplace(k.substr(prefix.size()), v);
  return out;
}

inline TensorMap load_nn_fixture(const std::string& name, MetadataMap* meta = nullptr) {
  return load_safetensors(std::filesystem::path(KG_FIXTURE_DIR) / name, meta);
}

/// A new empty directory under the system temp dir (removed by the caller or left to the OS).
inline std::filesystem::path fresh_temp_dir(const std::string& tag) {
  static std::atomic<int> counter{0};
  auto p = std::filesystem::temp_directory_path() /
           ("kg_nn_" + tag + "_" + std::to_string(::getpid()) + "_" + std::to_string(counter++));
  std::filesystem::remove_all(p);
  std::filesystem::create_directories(p);
  return p;
}

/// max |a - b| / max(max |b|, 1e-12): the error relative to the reference's scale.
inline double rel_max_err(const Tensor& a, const Tensor& b) {
  const auto x = a.to_vector<double>(), y = b.to_vector<double>();
  double d = 0, s = 0;
  for (size_t i = 0; i < x.size(); ++i) {
    d = std::max(d, std::fabs(x[i] - y[i]));
    s = std::max(s, std::fabs(y[i]));
  }
  return d / std::max(s, 1e-12);
}

}  // namespace kg::test
