// Random but valid KGposeNet inputs (index tables in range, plausible xyz) for shape and gradient tests.
#pragma once

#include <cstdint>
#include <vector>

#include "core/random.h"
#include "nn/kgpose/kgpose_net.h"

namespace kg::test {

inline kg::Tensor random_index_table(int64_t B, int64_t rows, int64_t cols, int64_t range,
                                     kg::Generator& gen) {
  std::vector<int64_t> v(static_cast<size_t>(B * rows * cols));
  for (auto& x : v) x = static_cast<int64_t>(gen.randint(static_cast<uint64_t>(range)));
  return kg::from_vector(v, {B, rows, cols});
}

/// Inputs for cfg (its num_points, image size, randla k / ratios) with B samples. Labels cycle through
/// 0..num_labels-1 so every class has points; they are set as the ground-truth labels.
inline kg::nn::kgpose::KGposeInputs random_kgpose_inputs(const kg::nn::kgpose::KGposeConfig& cfg, int64_t B,
                                                         kg::Generator& gen, int64_t num_labels = 4) {
  using kg::Tensor;
  kg::nn::kgpose::KGposeInputs in;
  const int64_t H = cfg.image_height, W = cfg.image_width, N = cfg.num_points, K = cfg.randla.k_n;
  in.rgb = kg::randn({B, 3, H, W}, gen);
  std::vector<float> pts(static_cast<size_t>(B * N * 9));
  for (int64_t i = 0; i < B * N; ++i) {
    float* p = &pts[static_cast<size_t>(i * 9)];
    p[0] = static_cast<float>(gen.uniform(-0.2, 0.2));
    p[1] = static_cast<float>(gen.uniform(-0.15, 0.15));
    p[2] = static_cast<float>(gen.uniform(0.7, 1.0));
    for (int c = 3; c < 6; ++c) p[c] = static_cast<float>(gen.uniform());
    p[6] = 0, p[7] = 0, p[8] = -1;
  }
  in.points = kg::from_vector(pts, {B, N, 9});
  in.randla.features = in.points.permute({0, 2, 1}).contiguous();
  std::vector<int64_t> choose(static_cast<size_t>(B * N)), labels(static_cast<size_t>(B * N));
  for (int64_t i = 0; i < B * N; ++i) {
    choose[static_cast<size_t>(i)] = static_cast<int64_t>(gen.randint(static_cast<uint64_t>(H * W)));
    labels[static_cast<size_t>(i)] = (i % N) % num_labels;
  }
  in.choose = kg::from_vector(choose, {B, N});
  in.labels = kg::from_vector(labels, {B, N});
  int64_t n[5];
  n[0] = N;
  for (int i = 0; i < 4; ++i) n[i + 1] = n[i] / cfg.randla.sub_sampling_ratio[static_cast<size_t>(i)];
  for (int i = 0; i < 4; ++i) {
    in.randla.xyz.push_back(in.points.narrow(1, 0, n[i]).narrow(2, 0, 3).contiguous());
    in.randla.neigh_idx.push_back(random_index_table(B, n[i], K, n[i], gen));
    in.randla.sub_idx.push_back(random_index_table(B, n[i + 1], K, n[i], gen));
    in.randla.interp_idx.push_back(random_index_table(B, n[i], 1, n[i + 1], gen));
  }
  const int64_t ds_s[4] = {4, 8, 8, 8}, up_s[3] = {4, 2, 2};
  for (size_t i = 0; i < 4; ++i) {
    const int64_t hw = ((H + ds_s[i] - 1) / ds_s[i]) * ((W + ds_s[i] - 1) / ds_s[i]);
    in.r2p_ds[i] = random_index_table(B, n[i + 1], K, hw, gen);
    in.p2r_ds[i] = random_index_table(B, hw, 1, n[i + 1], gen);
  }
  for (size_t j = 0; j < 3; ++j) {
    const int64_t hw = ((H + up_s[j] - 1) / up_s[j]) * ((W + up_s[j] - 1) / up_s[j]);
    in.r2p_up[j] = random_index_table(B, n[3 - j], K, hw, gen);
    in.p2r_up[j] = random_index_table(B, hw, 1, n[3 - j], gen);
  }
  return in;
}

/// A tiny network config for fast tests: 64x80 images, 1024 points; attention reduction 2 so that the
/// 8-channel gates keep 4 hidden units (one unit can be a dead ReLU from initialisation).
inline kg::nn::kgpose::KGposeConfig tiny_kgpose_config() {
  auto c = kg::nn::kgpose::KGposeConfig::small();
  c.num_points = 1024;
  c.image_height = 64;
  c.image_width = 80;
  c.rgb_width_mult = 0.125;
  c.graph_layers = 1;
  c.attention_reduction = 2;
  return c;
}

}  // namespace kg::test
