// The point branch of FFB6D: RandLA-Net (facts.md §3.2-3.3) as ported in FFB6D's models/RandLA/RandLANet.py,
// with the same module names (fc0, dilated_res_blocks.i.{mlp1, lfa, mlp2, shortcut}, decoder_blocks.j, and
// pytorch_utils' "conv" / "bn.bn" inside every shared MLP) so that FFB6D weights map key for key.
// Point features are (B, C, N) here (FFB6D carries a trailing 1: (B, C, N, 1)); neighbour features (B, C, N,
// K). decoder_0, fc1-fc3 and the dropout of RandLA-Net are not built: FFB6D does not use them.
#pragma once

#include <cstdint>
#include <memory>
#include <vector>

#include "core/random.h"
#include "nn/batch_norm.h"
#include "nn/sequential.h"

namespace kg::nn {

/// pytorch_utils.Conv2d / Conv1d with kernel 1: "conv" (weight (out, in, 1, 1), or (out, in, 1) for the
/// Conv1d form; a bias only without BN) -> "bn.bn" (BatchNorm, eps and momentum of the config) -> activation.
/// Weights ~ kaiming_normal (a = 0, fan_in), conv bias 0, BN weight 1 / bias 0, as pytorch_utils initialises.
class SharedMlp : public UnaryModule {
 public:
  enum class Act { none, leaky_relu, relu };
  struct Options {
    int64_t in = 1, out = 1;
    bool bn = true;
    Act act = Act::leaky_relu;  // LeakyReLU(0.2), pytorch_utils' default
    bool conv1d = false;        // (out, in, 1) weight and BatchNorm1d (fc0)
    double bn_eps = 1e-6, bn_momentum = 0.99;
  };
  SharedMlp(const Options& opt, Generator& gen);
  /// x: (B, in, ...) -> (B, out, ...) (any trailing dims: (B, C, N) or (B, C, N, K)).
  Tensor forward(const Tensor& x) const override;

  std::shared_ptr<UnaryModule> conv;    // "conv": a Conv2d (1x1) or Conv1d (kernel 1)
  Tensor weight, bias;                  // conv's "weight" and "bias" (bias undefined with BN)
  std::shared_ptr<BatchNormBase> norm;  // "bn.bn"; null without BN

 private:
  Options opt_;
};

/// Attentive pooling: scores = softmax over K of fc(f) (fc: 1x1, d -> d, no bias, PyTorch default init),
/// f_agg = sum_K f * scores -> mlp (SharedMlp d -> d_out).
class AttPooling : public Module {
 public:
  AttPooling(int64_t d_in, int64_t d_out, const SharedMlp::Options& base, Generator& gen);
  /// f: (B, d_in, N, K) -> (B, d_out, N).
  Tensor forward(const Tensor& f) const;
  Tensor fc_weight;  // "fc.weight" (d_in, d_in, 1, 1)
  std::shared_ptr<SharedMlp> mlp;
};

/// Local spatial encoding input: for centre p_i and neighbours p_k the 10 channels
/// [|p_i - p_k|, p_i - p_k, p_i, p_k]. xyz: (B, N, 3), neigh_idx: (B, N, K) i64 -> (B, 10, N, K).
/// Not differentiable in xyz (coordinates are data).
Tensor relative_pos_encoding(const Tensor& xyz, const Tensor& neigh_idx);

/// Building block (LFA): LocSE (mlp1: 10 -> d/2) + neighbour features -> att_pooling_1 (d -> d/2);
/// mlp2 (d/2 -> d/2) on the encoded positions, neighbours of the pooled features -> att_pooling_2 (d -> d).
class BuildingBlock : public Module {
 public:
  BuildingBlock(int64_t d_out, const SharedMlp::Options& base, Generator& gen);
  /// xyz: (B, N, 3), feature: (B, d/2, N), neigh_idx: (B, N, K) -> (B, d, N).
  Tensor forward(const Tensor& xyz, const Tensor& feature, const Tensor& neigh_idx) const;
  std::shared_ptr<SharedMlp> mlp1, mlp2;
  std::shared_ptr<AttPooling> att_pooling_1, att_pooling_2;
};

/// Dilated residual block: mlp1 (d_in -> d/2) -> lfa (-> d) -> mlp2 (d -> 2d, BN, no activation), plus
/// shortcut (d_in -> 2d, BN, no activation); LeakyReLU(0.2) of the sum.
class DilatedResBlock : public Module {
 public:
  DilatedResBlock(int64_t d_in, int64_t d_out, const SharedMlp::Options& base, Generator& gen);
  /// feature: (B, d_in, N), xyz: (B, N, 3), neigh_idx: (B, N, K) -> (B, 2 d_out, N).
  Tensor forward(const Tensor& feature, const Tensor& xyz, const Tensor& neigh_idx) const;
  std::shared_ptr<SharedMlp> mlp1, mlp2, shortcut;
  std::shared_ptr<BuildingBlock> lfa;
};

struct RandlaConfig {  // FFB6D's ConfigRandLA for YCB
  int64_t k_n = 16;
  int64_t num_layers = 4;
  int64_t num_points = 12800;
  std::vector<int64_t> sub_sampling_ratio{4, 4, 4, 4};
  std::vector<int64_t> d_out{32, 64, 128, 256};
  int64_t in_c = 9;
  // pytorch_utils' BatchNorm: eps 1e-6 and PyTorch momentum 0.99 (a mis-port of TF's decay 0.99; kept so that
  // training matches FFB6D, facts.md §3.2).
  double bn_eps = 1e-6, bn_momentum = 0.99;
};

/// The neighbour tables of one point cloud pyramid (made by the data pipeline). Level i has N_i points
/// (N_0 = N, N_{i+1} = N_i / ratio_i). All indices i64.
struct RandlaInputs {
  Tensor features;                 // (B, in_c, N_0)
  std::vector<Tensor> xyz;         // [i]: (B, N_i, 3)
  std::vector<Tensor> neigh_idx;   // [i]: (B, N_i, K), into level i
  std::vector<Tensor> sub_idx;     // [i]: (B, N_{i+1}, K), into level i (the first N_{i+1} rows of neigh_idx)
  std::vector<Tensor> interp_idx;  // [i]: (B, N_i, 1), into level i + 1 (nearest sub-sampled point)
};

/// Outputs of every stage: enc[i] is dilated_res_blocks[i]'s output at level i (before sampling, 2 d_out[i]
/// channels), sampled[i] = random_sample(enc[i]) at level i + 1, dec[j] the decoder output at level
/// num_layers - 1 - j (channels 2 d_out[-j-2] for j < num_layers - 1, then 2 d_out[0]).
struct RandlaFeatures {
  std::vector<Tensor> enc, sampled, dec;
};

/// FFB6D's RandLA-Net encoder-decoder. The stage functions mirror ffb6d.py's rndla_pre_stages (fc0),
/// rndla_ds_stages[i] (dilated_res_blocks[i]) and rndla_up_stages[j] (decoder_blocks[j]).
class RandlaNet : public Module {
 public:
  RandlaNet(const RandlaConfig& cfg, Generator& gen);

  /// fc0: (B, in_c, N) -> (B, 8, N).
  Tensor pre(const Tensor& features) const;
  /// dilated_res_blocks[i]: (B, C_i, N_i) -> (B, 2 d_out[i], N_i).
  Tensor ds_stage(int i, const Tensor& feature, const Tensor& xyz, const Tensor& neigh_idx) const;
  /// decoder_blocks[j] on cat(skip, nearest_interpolation(feature, interp_idx)) (skip first, as FFB6D).
  Tensor up_stage(int j, const Tensor& skip, const Tensor& feature, const Tensor& interp_idx) const;
  /// Encoder and decoder without fusion. Throws kg::Error naming the table when a level's shapes disagree.
  RandlaFeatures forward(const RandlaInputs& in) const;

  /// Max over the K neighbours of each kept point: feature (B, C, N), sub_idx (B, M, K) -> (B, C, M).
  static Tensor random_sample(const Tensor& feature, const Tensor& sub_idx);
  /// Copy of the nearest coarse point: feature (B, C, M), interp_idx (B, N, 1) -> (B, C, N).
  static Tensor nearest_interpolation(const Tensor& feature, const Tensor& interp_idx);

  /// Channels of enc[i] (2 d_out[i]) and dec[j].
  std::vector<int64_t> ds_channels() const;
  std::vector<int64_t> up_channels() const;
  const RandlaConfig& config() const { return cfg_; }

  std::shared_ptr<SharedMlp> fc0;
  std::shared_ptr<ModuleList> dilated_res_blocks, decoder_blocks;

 private:
  RandlaConfig cfg_;
};

}  // namespace kg::nn
