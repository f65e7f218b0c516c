// RandLA-Net (FFB6D's port): shared MLPs, LocSE, attentive pooling, dilated residual blocks, encoder-decoder.
#include "nn/kgpose/randla_net.h"

#include "core/ops.h"
#include "nn/conv.h"
#include "nn/init.h"

namespace kg::nn {

namespace {
// pytorch_utils' _BNBase: a Sequential holding the BatchNorm as "bn" (hence the "bn.bn." keys).
class BnHolder : public Module {
 public:
  explicit BnHolder(std::shared_ptr<BatchNormBase> bn) { register_module("bn", std::move(bn)); }
};
}  // namespace

SharedMlp::SharedMlp(const Options& o, Generator& gen) : opt_(o) {
  if (o.conv1d) {
    auto c = std::make_shared<Conv1d>(Conv1d::Options{o.in, o.out, 1, !o.bn}, gen);
    weight = c->weight;
    bias = c->bias;
    conv = register_module("conv", c);
  } else {
    auto c = std::make_shared<Conv2d>(Conv2d::Options{o.in, o.out, 1, 1, 0, 1, !o.bn}, gen);
    weight = c->weight;
    bias = c->bias;
    conv = register_module("conv", c);
  }
  {
    NoGradGuard ng;
    copy_(weight, init::kaiming_normal(weight.shape(), gen));
    if (bias.defined()) zero_(bias);
  }
  if (o.bn) {
    BatchNormBase::Options bo;
    bo.num_features = o.out;
    bo.eps = o.bn_eps;
    bo.momentum = o.bn_momentum;
    if (o.conv1d)
      norm = std::make_shared<BatchNorm1d>(bo);
    else
      norm = std::make_shared<BatchNorm2d>(bo);
    register_module("bn", std::make_shared<BnHolder>(norm));
  }
}

Tensor SharedMlp::forward(const Tensor& x) const {
  KG_CHECK(x.dim() >= 3 && x.size(1) == opt_.in, "SharedMlp: expected (B, ", opt_.in, ", N, ...), got ",
           shape_str(x.shape()));
  Tensor y = pointwise_conv(x, weight, bias);
  if (norm) {
    // BatchNorm2d wants 4 dims; (B, C, N) becomes (B, C, N, 1) exactly as FFB6D's tensors are.
    if (!opt_.conv1d && y.dim() == 3)
      y = norm->forward(y.unsqueeze(3)).squeeze(3);
    else
      y = norm->forward(y);
  }
  switch (opt_.act) {
    case Act::leaky_relu: return leaky_relu(y, 0.2);
    case Act::relu: return relu(y);
    case Act::none: break;
  }
  return y;
}

AttPooling::AttPooling(int64_t d_in, int64_t d_out, const SharedMlp::Options& base, Generator& gen) {
  auto fc =
      register_module("fc", std::make_shared<Conv2d>(Conv2d::Options{d_in, d_in, 1, 1, 0, 1, false}, gen));
  fc_weight = fc->weight;
  SharedMlp::Options mo = base;
  mo.in = d_in;
  mo.out = d_out;
  mlp = register_module("mlp", std::make_shared<SharedMlp>(mo, gen));
}

Tensor AttPooling::forward(const Tensor& f) const {
  KG_CHECK(f.dim() == 4, "AttPooling: expected (B, d, N, K), got ", shape_str(f.shape()));
  Tensor scores = softmax(pointwise_conv(f, fc_weight, Tensor()), 3);
  return mlp->forward(sum(mul(f, scores), {3}));
}

Tensor relative_pos_encoding(const Tensor& xyz, const Tensor& neigh_idx) {
  KG_CHECK(xyz.dim() == 3 && xyz.size(2) == 3, "relative_pos_encoding: expected xyz (B, N, 3), got ",
           shape_str(xyz.shape()));
  KG_CHECK(neigh_idx.dim() == 3 && neigh_idx.size(0) == xyz.size(0) && neigh_idx.size(1) == xyz.size(1),
           "relative_pos_encoding: expected neigh_idx (B, N, K) with (B, N) = (", xyz.size(0), ", ",
           xyz.size(1), "), got ", shape_str(neigh_idx.shape()));
  const int64_t B = xyz.size(0), N = xyz.size(1), K = neigh_idx.size(2);
  Tensor pts = xyz.detach().transpose(1, 2);      // (B, 3, N)
  Tensor nbr = gather_neighbors(pts, neigh_idx);  // (B, 3, N, K)
  Tensor tile = pts.unsqueeze(3).expand({B, 3, N, K});
  Tensor rel = sub(tile, nbr);
  Tensor dis = sqrt(sum(square(rel), {1}, true));  // (B, 1, N, K)
  return cat({dis, rel, tile, nbr}, 1);
}

BuildingBlock::BuildingBlock(int64_t d_out, const SharedMlp::Options& base, Generator& gen) {
  SharedMlp::Options o = base;
  o.in = 10;
  o.out = d_out / 2;
  mlp1 = register_module("mlp1", std::make_shared<SharedMlp>(o, gen));
  att_pooling_1 = register_module("att_pooling_1", std::make_shared<AttPooling>(d_out, d_out / 2, base, gen));
  o.in = d_out / 2;
  mlp2 = register_module("mlp2", std::make_shared<SharedMlp>(o, gen));
  att_pooling_2 = register_module("att_pooling_2", std::make_shared<AttPooling>(d_out, d_out, base, gen));
}

Tensor BuildingBlock::forward(const Tensor& xyz, const Tensor& feature, const Tensor& neigh_idx) const {
  Tensor f_xyz = mlp1->forward(relative_pos_encoding(xyz, neigh_idx));   // (B, d/2, N, K)
  Tensor f_cat = cat({gather_neighbors(feature, neigh_idx), f_xyz}, 1);  // neighbours first, as FFB6D
  Tensor f_agg = att_pooling_1->forward(f_cat);                          // (B, d/2, N)
  f_xyz = mlp2->forward(f_xyz);
  f_cat = cat({gather_neighbors(f_agg, neigh_idx), f_xyz}, 1);
  return att_pooling_2->forward(f_cat);  // (B, d, N)
}

DilatedResBlock::DilatedResBlock(int64_t d_in, int64_t d_out, const SharedMlp::Options& base,
                                 Generator& gen) {
  SharedMlp::Options o = base;
  o.in = d_in;
  o.out = d_out / 2;
  mlp1 = register_module("mlp1", std::make_shared<SharedMlp>(o, gen));
  lfa = register_module("lfa", std::make_shared<BuildingBlock>(d_out, base, gen));
  o.in = d_out;
  o.out = 2 * d_out;
  o.act = SharedMlp::Act::none;
  mlp2 = register_module("mlp2", std::make_shared<SharedMlp>(o, gen));
  o.in = d_in;
  shortcut = register_module("shortcut", std::make_shared<SharedMlp>(o, gen));
}

Tensor DilatedResBlock::forward(const Tensor& feature, const Tensor& xyz, const Tensor& neigh_idx) const {
  Tensor f = mlp2->forward(lfa->forward(xyz, mlp1->forward(feature), neigh_idx));
  return leaky_relu(add(f, shortcut->forward(feature)), 0.2);
}

RandlaNet::RandlaNet(const RandlaConfig& c, Generator& gen) : cfg_(c) {
  KG_CHECK(c.num_layers >= 1 && static_cast<int64_t>(c.d_out.size()) == c.num_layers &&
               static_cast<int64_t>(c.sub_sampling_ratio.size()) == c.num_layers,
           "RandlaNet: num_layers ", c.num_layers, " needs that many d_out (", c.d_out.size(),
           ") and sub_sampling_ratio (", c.sub_sampling_ratio.size(), ") entries");
  SharedMlp::Options base;
  base.bn_eps = c.bn_eps;
  base.bn_momentum = c.bn_momentum;
  SharedMlp::Options o0 = base;
  o0.in = c.in_c;
  o0.out = 8;
  o0.conv1d = true;
  fc0 = register_module("fc0", std::make_shared<SharedMlp>(o0, gen));
  dilated_res_blocks = register_module("dilated_res_blocks", std::make_shared<ModuleList>());
  int64_t d_in = 8;
  for (int64_t i = 0; i < c.num_layers; ++i) {
    dilated_res_blocks->push_back(std::make_shared<DilatedResBlock>(d_in, c.d_out[i], base, gen));
    d_in = 2 * c.d_out[i];
  }
  decoder_blocks = register_module("decoder_blocks", std::make_shared<ModuleList>());
  int64_t d = d_in;
  const int64_t L = c.num_layers;
  for (int64_t j = 0; j < L; ++j) {
    SharedMlp::Options o = base;
    if (j < L - 1) {
      o.in = d + 2 * c.d_out[L - j - 2];
      o.out = 2 * c.d_out[L - j - 2];
    } else {
      o.in = 4 * c.d_out[0];
      o.out = 2 * c.d_out[0];
    }
    d = o.out;
    decoder_blocks->push_back(std::make_shared<SharedMlp>(o, gen));
  }
}

Tensor RandlaNet::pre(const Tensor& features) const { return fc0->forward(features); }

Tensor RandlaNet::ds_stage(int i, const Tensor& feature, const Tensor& xyz, const Tensor& neigh_idx) const {
  KG_CHECK(i >= 0 && i < cfg_.num_layers, "RandlaNet::ds_stage: stage ", i, " out of range");
  return dilated_res_blocks->at<DilatedResBlock>(i)->forward(feature, xyz, neigh_idx);
}

Tensor RandlaNet::up_stage(int j, const Tensor& skip, const Tensor& feature, const Tensor& interp_idx) const {
  KG_CHECK(j >= 0 && j < cfg_.num_layers, "RandlaNet::up_stage: stage ", j, " out of range");
  return decoder_blocks->at<SharedMlp>(j)->forward(
      cat({skip, nearest_interpolation(feature, interp_idx)}, 1));
}

Tensor RandlaNet::random_sample(const Tensor& feature, const Tensor& sub_idx) {
  return max(gather_neighbors(feature, sub_idx), 3).values;
}

Tensor RandlaNet::nearest_interpolation(const Tensor& feature, const Tensor& interp_idx) {
  KG_CHECK(interp_idx.dim() == 3 && interp_idx.size(2) == 1,
           "nearest_interpolation: expected interp_idx (B, N, 1), got ", shape_str(interp_idx.shape()));
  return gather_points(feature, interp_idx.squeeze(2));
}

RandlaFeatures RandlaNet::forward(const RandlaInputs& in) const {
  const int64_t L = cfg_.num_layers;
  auto check_levels = [&](const std::vector<Tensor>& v, const char* name) {
    KG_CHECK(static_cast<int64_t>(v.size()) == L, "RandlaNet: ", name, " has ", v.size(),
             " levels, expected ", L);
  };
  check_levels(in.xyz, "xyz");
  check_levels(in.neigh_idx, "neigh_idx");
  check_levels(in.sub_idx, "sub_idx");
  check_levels(in.interp_idx, "interp_idx");
  KG_CHECK(in.features.dim() == 3 && in.features.size(1) == cfg_.in_c, "RandlaNet: expected features (B, ",
           cfg_.in_c, ", N), got ", shape_str(in.features.shape()));
  for (int64_t i = 0; i < L; ++i) {
    const int64_t n = in.xyz[i].size(1);
    KG_CHECK(in.neigh_idx[i].dim() == 3 && in.neigh_idx[i].size(1) == n, "RandlaNet: neigh_idx[", i, "] is ",
             shape_str(in.neigh_idx[i].shape()), ", expected (B, ", n, ", K)");
    KG_CHECK(in.interp_idx[i].dim() == 3 && in.interp_idx[i].size(1) == n, "RandlaNet: interp_idx[", i,
             "] is ", shape_str(in.interp_idx[i].shape()), ", expected (B, ", n, ", 1)");
    if (i + 1 < L)
      KG_CHECK(in.sub_idx[i].size(1) == in.xyz[i + 1].size(1), "RandlaNet: sub_idx[", i, "] has ",
               in.sub_idx[i].size(1), " rows but xyz[", i + 1, "] has ", in.xyz[i + 1].size(1), " points");
  }
  KG_CHECK(in.features.size(2) == in.xyz[0].size(1), "RandlaNet: features have ", in.features.size(2),
           " points but xyz[0] has ", in.xyz[0].size(1));

  RandlaFeatures out;
  Tensor f = pre(in.features);
  for (int64_t i = 0; i < L; ++i) {
    out.enc.push_back(ds_stage(static_cast<int>(i), f, in.xyz[i], in.neigh_idx[i]));
    out.sampled.push_back(random_sample(out.enc.back(), in.sub_idx[i]));
    f = out.sampled.back();
  }
  // Skips: enc[0] at level 0 and sampled[i] at level i + 1; the decoder walks back from the coarsest level.
  for (int64_t j = 0; j < L; ++j) {
    const Tensor& skip = j < L - 1 ? out.sampled[L - j - 2] : out.enc[0];
    f = up_stage(static_cast<int>(j), skip, f, in.interp_idx[L - j - 1]);
    out.dec.push_back(f);
  }
  return out;
}

std::vector<int64_t> RandlaNet::ds_channels() const {
  std::vector<int64_t> c;
  for (int64_t d : cfg_.d_out) c.push_back(2 * d);
  return c;
}

std::vector<int64_t> RandlaNet::up_channels() const {
  std::vector<int64_t> c;
  const int64_t L = cfg_.num_layers;
  for (int64_t j = 0; j < L; ++j) c.push_back(j < L - 1 ? 2 * cfg_.d_out[L - j - 2] : 2 * cfg_.d_out[0]);
  return c;
}

}  // namespace kg::nn
