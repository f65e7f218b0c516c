#include "nn/kgpose/kgpose_net.h"

#include <algorithm>
#include <map>
#include <string>

#include "core/autograd/grad_mode.h"
#include "core/check.h"
#include "core/ops.h"
#include "nn/kgpose/keypoint_fit.h"
#include "nn/kgpose/rotation.h"
#include "nn/kgpose/segment_pool.h"

namespace kg::nn::kgpose {
namespace {

std::string shape_or_undef(const Tensor& t) {
  return t.defined() ? shape_str(t.shape()) : std::string("undefined");
}

void check_positive(int64_t v, const char* name) {
  KG_CHECK(v >= 1, "KGposeConfig: ", name, " must be >= 1, got ", v);
}

void check_widths(const std::vector<int64_t>& w, const char* name) {
  for (int64_t v : w) KG_CHECK(v >= 1, "KGposeConfig: every width of ", name, " must be >= 1, got ", v);
}

// Checks a (B, rows, cols) i64 table; cols = 0 accepts any column count >= 1.
void check_table(const Tensor& t, const std::string& name, int64_t B, int64_t rows, int64_t cols) {
  KG_CHECK(t.defined() && t.dim() == 3 && t.dtype() == DType::i64, "KGposeNet: expected ", name, " (", B,
           ", ", rows, ", ", cols > 0 ? std::to_string(cols) : std::string("K"), ") i64, got ",
           shape_or_undef(t), t.defined() ? std::string(" ") + dtype_name(t.dtype()) : std::string());
  KG_CHECK(t.size(0) == B && t.size(1) == rows && (cols > 0 ? t.size(2) == cols : t.size(2) >= 1),
           "KGposeNet: expected ", name, " (", B, ", ", rows, ", ", cols > 0 ? std::to_string(cols) : "K",
           "), got ", shape_str(t.shape()));
}

// Stride-s feature map size of an H x W input, as the RGB branch's stride-2 layers round (up).
int64_t strided(int64_t n, int64_t s) { return (n + s - 1) / s; }

}  // namespace

KGposeConfig KGposeConfig::small() {
  KGposeConfig c;
  c.num_points = 2048;
  c.image_height = 120;
  c.image_width = 160;
  c.rgb_width_mult = 0.25;
  c.randla.d_out = {8, 16, 32, 64};
  c.ds_rgbd_channels = {16, 32, 64, 128};
  c.up_rgbd_channels = {64, 32, 16};
  c.final_rgbd_channels = 32;
  // CBAM's reduction 16 would leave one hidden ReLU unit in the 16-channel gates, which can be dead from the
  // start (zero gradient to the gate MLP); 4 keeps at least 4 units.
  c.attention_reduction = 4;
  c.seg_hidden = {32, 32};
  c.kp_hidden = {32, 32};
  c.kp_graph_channels = 16;
  c.graph_width = 16;
  c.graph_layers = 2;
  c.graph_k = 8;
  c.graph_out = 32;
  c.rot_hidden = {32, 32};
  c.trans_hidden = {32, 32};
  return c;
}

void KGposeConfig::validate() const {
  KG_CHECK(num_classes >= 2, "KGposeConfig: num_classes must be >= 2 (background + objects), got ",
           num_classes);
  check_positive(num_keypoints, "num_keypoints");
  check_positive(image_height, "image_height");
  check_positive(image_width, "image_width");
  KG_CHECK(image_height % 8 == 0 && image_width % 8 == 0,
           "KGposeConfig: image_height and image_width must be ",
           "multiples of 8 (the RGB branch's output stride), got ", image_height, "x", image_width);
  KG_CHECK(rgb_width_mult > 0 && rgb_width_mult * 64 >= 1,
           "KGposeConfig: rgb_width_mult must give at least one ", "channel (> 1/64), got ", rgb_width_mult);
  KG_CHECK(rgb_drop_1 >= 0 && rgb_drop_1 <= 1 && rgb_drop_2 >= 0 && rgb_drop_2 <= 1,
           "KGposeConfig: rgb_drop_1/rgb_drop_2 must be in [0, 1], got ", rgb_drop_1, ", ", rgb_drop_2);
  KG_CHECK(randla.num_layers == 4 && randla.d_out.size() == 4 && randla.sub_sampling_ratio.size() == 4,
           "KGposeConfig: the point branch must have 4 layers (FFB6D's fusion stages), got num_layers ",
           randla.num_layers, " with ", randla.d_out.size(), " widths and ", randla.sub_sampling_ratio.size(),
           " ratios");
  check_widths(randla.d_out, "randla.d_out");
  check_positive(randla.k_n, "randla.k_n");
  KG_CHECK(randla.in_c >= 3, "KGposeConfig: randla.in_c must be >= 3 (xyz first), got ", randla.in_c);
  int64_t n = num_points;
  for (int64_t i = 0; i < 4; ++i) {
    const int64_t r = randla.sub_sampling_ratio[static_cast<size_t>(i)];
    KG_CHECK(r >= 1, "KGposeConfig: randla.sub_sampling_ratio[", i, "] must be >= 1, got ", r);
    KG_CHECK(n >= randla.k_n, "KGposeConfig: num_points ", num_points, " leaves ", n, " points at level ", i,
             ", fewer than randla.k_n = ", randla.k_n);
    n /= r;
  }
  KG_CHECK(n >= 1, "KGposeConfig: num_points ", num_points, " leaves no point after 4 sub-samplings");
  for (int64_t c : ds_rgbd_channels) check_positive(c, "ds_rgbd_channels");
  for (int64_t c : up_rgbd_channels) check_positive(c, "up_rgbd_channels");
  check_positive(final_rgbd_channels, "final_rgbd_channels");
  check_positive(attention_reduction, "attention_reduction");
  KG_CHECK(attention_spatial_kernel >= 1 && attention_spatial_kernel % 2 == 1,
           "KGposeConfig: attention_spatial_kernel must be odd and >= 1, got ", attention_spatial_kernel);
  check_widths(seg_hidden, "seg_hidden");
  check_widths(kp_hidden, "kp_hidden");
  check_widths(rot_hidden, "rot_hidden");
  check_widths(trans_hidden, "trans_hidden");
  check_widths(object_encoder, "object_encoder");
  KG_CHECK(object_outlier_factor >= 0, "KGposeConfig: object_outlier_factor must be >= 0 (0: off), got ",
           object_outlier_factor);
  KG_CHECK(!object_translation || !object_encoder.empty(),
           "KGposeConfig: object_translation needs an object_encoder (its widths are empty)");
  check_positive(kp_graph_channels, "kp_graph_channels");
  check_positive(graph_width, "graph_width");
  check_positive(graph_layers, "graph_layers");
  check_positive(graph_k, "graph_k");
  check_positive(graph_out, "graph_out");
  KG_CHECK(graph_sparse_ratio == randla.sub_sampling_ratio[0], "KGposeConfig: graph_sparse_ratio (",
           graph_sparse_ratio, ") must equal randla.sub_sampling_ratio[0] (", randla.sub_sampling_ratio[0],
           "): the sparse graph reuses RandLA's first sub-sample and its upsampling table");
  KG_CHECK(num_points / graph_sparse_ratio >= graph_k, "KGposeConfig: the sparse graph has ",
           num_points / graph_sparse_ratio, " points, fewer than graph_k = ", graph_k);
}

KGposeNet::KGposeNet(const KGposeConfig& cfg_in, Generator& gen) : cfg_(cfg_in) {
  cfg_.randla.num_points = cfg_.num_points;
  cfg_.validate();
  const KGposeConfig& c = cfg_;

  RgbBranchOptions ro;
  ro.width_mult = c.rgb_width_mult;
  ro.drop_1 = c.rgb_drop_1;
  ro.drop_2 = c.rgb_drop_2;
  ro.pretrained_backbone = c.pretrained_backbone;
  cnn = register_module("cnn", std::make_shared<RgbBranch>(ro, gen));
  rndla = register_module("rndla", std::make_shared<RandlaNet>(c.randla, gen));
  const auto rgb_ds = cnn->ds_channels(), rgb_up = cnn->up_channels();
  const auto pt_ds = rndla->ds_channels(), pt_up = rndla->up_channels();

  auto fusion_opt = [&](int64_t cr, int64_t cp, int64_t crgbd) {
    FusionStageOptions o;
    o.rgb_channels = cr;
    o.point_channels = cp;
    o.rgbd_channels = crgbd;
    o.reduction = c.attention_reduction;
    o.spatial_kernel = c.attention_spatial_kernel;
    o.bn_momentum = c.bn_momentum;
    return o;
  };
  auto point_att = [&](int64_t cx, int64_t cy) {
    AttentionOptions o;
    o.x_channels = cx;
    o.y_channels = cy;
    o.reduction = c.attention_reduction;
    o.bn_momentum = c.bn_momentum;
    return std::make_shared<PointAttention>(o, gen);
  };

  ds_fusion = register_module("ds_fusion", std::make_shared<ModuleList>());
  ds_short = register_module("ds_short", std::make_shared<ModuleList>());
  for (size_t i = 0; i < 4; ++i) {
    ds_fusion->push_back(
        std::make_shared<FusionStage>(fusion_opt(rgb_ds[i], pt_ds[i], c.ds_rgbd_channels[i]), gen));
    if (i > 0) ds_short->push_back(point_att(c.ds_rgbd_channels[i], c.ds_rgbd_channels[i - 1]));
  }
  up_fusion = register_module("up_fusion", std::make_shared<ModuleList>());
  up_short = register_module("up_short", std::make_shared<ModuleList>());
  up_long = register_module("up_long", std::make_shared<ModuleList>());
  for (size_t j = 0; j < 3; ++j) {
    up_fusion->push_back(
        std::make_shared<FusionStage>(fusion_opt(rgb_up[j], pt_up[j], c.up_rgbd_channels[j]), gen));
    const int64_t prev = j == 0 ? c.ds_rgbd_channels[3] : c.up_rgbd_channels[j - 1];
    up_short->push_back(point_att(c.up_rgbd_channels[j], prev));
    // Decoder stage j runs at level 3 - j, the level of encoder stage 2 - j's output.
    up_long->push_back(point_att(c.up_rgbd_channels[j], c.ds_rgbd_channels[2 - j]));
  }

  BatchNormBase::Options bo;
  bo.num_features = c.final_rgbd_channels;
  bo.momentum = c.bn_momentum;
  final_conv = register_module(
      "final_conv",
      std::make_shared<Conv1d>(Conv1d::Options{pt_up[3] + rgb_up[3], c.final_rgbd_channels, 1, false}, gen));
  final_bn = register_module("final_bn", std::make_shared<BatchNorm1d>(bo));
  final_short = register_module("final_short", point_att(c.final_rgbd_channels, c.up_rgbd_channels[2]));

  auto head = [&](int64_t in, const std::vector<int64_t>& hidden, int64_t out) {
    PointHead::Options o;
    o.in = in;
    o.hidden = hidden;
    o.out = out;
    o.bn_momentum = c.bn_momentum;
    return std::make_shared<PointHead>(o, gen);
  };
  seg_head = register_module("seg_head", head(c.final_rgbd_channels, c.seg_hidden, c.num_classes));
  kp_head = register_module("kp_head", head(c.final_rgbd_channels, c.kp_hidden, c.num_keypoints * 3));
  // The paper's pose branch (keypoint graph, local graph, heads) is built where it feeds an output: always,
  // unless the object-level encoder gives both the rotation and the translation.
  if (!c.object_translation) {
    kp_graph = register_module("kp_graph", std::make_shared<KeypointGraphEmbedding>(
                                               KeypointGraphEmbedding::Options{c.kp_graph_channels}, gen));
    LocalGraphEmbedding::Options lo;
    lo.in = c.final_rgbd_channels + c.kp_graph_channels;
    lo.width = c.graph_width;
    lo.layers = c.graph_layers;
    lo.k = c.graph_k;
    lo.sparse_ratio = c.graph_sparse_ratio;
    lo.out = c.graph_out;
    lo.bn_momentum = c.bn_momentum;
    local_graph = register_module("local_graph", std::make_shared<LocalGraphEmbedding>(lo, gen));
    if (c.object_encoder.empty())
      rot_head = register_module("rot_head", head(3 * c.graph_out, c.rot_hidden, 6));
    trans_head = register_module("trans_head", head(3 * c.graph_out, c.trans_hidden, 3));
  }
  if (!c.object_encoder.empty()) {
    ObjectPoseEncoder::Options oo;
    oo.widths = c.object_encoder;
    oo.hidden = c.rot_hidden;
    oo.num_classes = c.num_classes;
    oo.translation = c.object_translation;
    oo.inplane_augment = c.object_inplane_augment;
    oo.outlier_factor = c.object_outlier_factor;
    oo.normals = c.object_normals;
    object_encoder = register_module("object_encoder", std::make_shared<ObjectPoseEncoder>(oo, gen));
  }
  if (c.pixel_seg_head)
    pixel_seg_head = register_module("pixel_seg_head", head(rgb_up[3], c.seg_hidden, c.num_classes));

  model_keypoints_ = register_buffer("model_keypoints", zeros({c.num_classes, c.num_keypoints, 3}));
}

void KGposeNet::set_model_keypoints(const Tensor& kps) {
  KG_CHECK(kps.defined() && kps.dim() == 3 && kps.size(0) == cfg_.num_classes &&
               kps.size(1) == cfg_.num_keypoints && kps.size(2) == 3,
           "KGposeNet::set_model_keypoints: expected (", cfg_.num_classes, ", ", cfg_.num_keypoints,
           ", 3), got ", shape_or_undef(kps));
  NoGradGuard ng;
  copy_into(model_keypoints_, kps.to(DType::f32));
}

bool KGposeNet::has_model_keypoints() const {
  NoGradGuard ng;
  return max(abs(model_keypoints_)).item() > 0;
}

namespace {

// The object encoder on every pixel of each segment (KGposeInputs::dense_points, a pixel labelled as its
// nearest sampled point), its output taken back to the sampled points at their own pixels (choose).
ObjectPoseEncoder::Output dense_object_pose(const ObjectPoseEncoder& enc, const KGposeInputs& in,
                                            const Tensor& labels) {
  NoGradGuard ng;
  const int64_t B = labels.size(0), N = labels.size(1), P = in.dense_points.size(1);
  KG_CHECK(in.dense_nearest.defined() && in.dense_nearest.dim() == 2 && in.dense_nearest.size(0) == B &&
               in.dense_nearest.size(1) == P && in.dense_points.size(0) == B,
           "KGposeNet: dense_points ", shape_str(in.dense_points.shape()), " and dense_nearest ",
           in.dense_nearest.defined() ? shape_str(in.dense_nearest.shape()) : std::string("undefined"),
           " disagree (expected (B, P, 9) and (B, P), B = ", B, ")");
  const Tensor lab = labels.contiguous(), near = in.dense_nearest.contiguous();
  std::vector<int64_t> dense_labels(static_cast<size_t>(B * P), 0);
  const int64_t* l = lab.data<int64_t>();
  const int64_t* nn = near.data<int64_t>();
  for (int64_t b = 0; b < B; ++b)
    for (int64_t p = 0; p < P; ++p) {
      const int64_t n = nn[b * P + p];
      KG_CHECK(n < N, "KGposeNet: dense_nearest names point ", n, " of ", N);
      if (n >= 0) dense_labels[static_cast<size_t>(b * P + p)] = l[b * N + n];
    }
  // Each sampled point takes its segment's output from a pixel of the segment (the first), or, for a segment
  // without a measured pixel, from its own sampled-point encoding: rows of [dense ; sparse]. The sparse pass
  // runs only when some segment needs it.
  std::vector<int64_t> row(static_cast<size_t>(B * N));
  bool need_sparse = false;
  for (int64_t b = 0; b < B; ++b) {
    std::map<int64_t, int64_t> first;  // label -> its first pixel
    for (int64_t p = 0; p < P; ++p) {
      const int64_t c = dense_labels[static_cast<size_t>(b * P + p)];
      if (c > 0) first.emplace(c, p);
    }
    for (int64_t n = 0; n < N; ++n) {
      const auto it = first.find(l[b * N + n]);
      row[static_cast<size_t>(b * N + n)] = it != first.end() ? it->second : P + n;
      need_sparse = need_sparse || (it == first.end() && l[b * N + n] > 0);
    }
  }
  const ObjectPoseEncoder::Output d =
      enc.forward(in.dense_points, from_vector<int64_t>(dense_labels, {B, P}));
  ObjectPoseEncoder::Output sp;
  if (need_sparse) sp = enc.forward(in.points, labels);
  const Tensor rows = from_vector<int64_t>(row, {B, N});
  // Without the sparse pass a background point (row P + n; it forms no segment) gets the identity and t = 0.
  auto pick = [&](const Tensor& dense, const Tensor& sparse, const std::vector<float>& fill) {
    const int64_t width = static_cast<int64_t>(fill.size());
    const Tensor lower = sparse.defined() ? sparse.reshape({B, N, width})
                                          : from_vector<float>(fill, {1, 1, width}).expand({B, N, width});
    const Tensor both = cat({dense.reshape({B, P, width}), lower.to(dense.dtype())}, 1);  // (B, P + N, w)
    return gather_points(both.permute({0, 2, 1}).contiguous(), rows).permute({0, 2, 1}).contiguous();
  };
  ObjectPoseEncoder::Output out;
  out.R = pick(d.R, sp.R, {1, 0, 0, 0, 1, 0, 0, 0, 1}).reshape({B, N, 3, 3});
  if (d.t.defined()) out.t = pick(d.t, sp.t, {0, 0, 0});
  return out;
}

}  // namespace

KGposeOutputs KGposeNet::forward(const KGposeInputs& in) const {
  const KGposeConfig& c = cfg_;
  KG_CHECK(in.rgb.defined() && in.rgb.dim() == 4 && in.rgb.size(1) == 3 && in.rgb.dtype() == DType::f32,
           "KGposeNet: expected rgb (B, 3, H, W) f32, got ", shape_or_undef(in.rgb));
  const int64_t B = in.rgb.size(0), H = in.rgb.size(2), W = in.rgb.size(3), N = c.num_points;
  KG_CHECK(in.points.defined() && in.points.dim() == 3 && in.points.size(0) == B && in.points.size(1) == N &&
               in.points.size(2) >= 3,
           "KGposeNet: expected points (", B, ", ", N, ", C >= 3), got ", shape_or_undef(in.points));
  KG_CHECK(in.choose.defined() && in.choose.dim() == 2 && in.choose.size(0) == B && in.choose.size(1) == N &&
               in.choose.dtype() == DType::i64,
           "KGposeNet: expected choose (", B, ", ", N, ") i64, got ", shape_or_undef(in.choose));
  KG_CHECK(in.randla.features.defined() && in.randla.features.dim() == 3 && in.randla.features.size(0) == B &&
               in.randla.features.size(2) == N,
           "KGposeNet: expected point features (", B, ", ", c.randla.in_c, ", ", N, "), got ",
           shape_or_undef(in.randla.features));
  KG_CHECK(in.randla.xyz.size() == 4 && in.randla.neigh_idx.size() == 4 && in.randla.sub_idx.size() == 4 &&
               in.randla.interp_idx.size() == 4,
           "KGposeNet: expected 4 levels of xyz / neigh_idx / sub_idx / interp_idx, got ",
           in.randla.xyz.size(), " / ", in.randla.neigh_idx.size(), " / ", in.randla.sub_idx.size(), " / ",
           in.randla.interp_idx.size());
  std::array<int64_t, 5> n_lvl{};
  n_lvl[0] = N;
  for (size_t i = 0; i < 4; ++i) n_lvl[i + 1] = n_lvl[i] / c.randla.sub_sampling_ratio[i];
  for (size_t i = 0; i < 4; ++i) {
    const std::string s = std::to_string(i);
    KG_CHECK(in.randla.xyz[i].defined() && in.randla.xyz[i].dim() == 3 && in.randla.xyz[i].size(0) == B &&
                 in.randla.xyz[i].size(1) == n_lvl[i] && in.randla.xyz[i].size(2) == 3,
             "KGposeNet: expected xyz[", i, "] (", B, ", ", n_lvl[i], ", 3), got ",
             shape_or_undef(in.randla.xyz[i]));
    check_table(in.randla.neigh_idx[i], "neigh_idx[" + s + "]", B, n_lvl[i], c.randla.k_n);
    check_table(in.randla.sub_idx[i], "sub_idx[" + s + "]", B, n_lvl[i + 1], 0);
    check_table(in.randla.interp_idx[i], "interp_idx[" + s + "]", B, n_lvl[i], 1);
  }
  const std::array<int64_t, 4> ds_stride{4, 8, 8, 8};
  const std::array<int64_t, 3> up_stride{4, 2, 2};
  for (size_t i = 0; i < 4; ++i) {
    const int64_t hw = strided(H, ds_stride[i]) * strided(W, ds_stride[i]);
    check_table(in.r2p_ds[i], "r2p_ds[" + std::to_string(i) + "]", B, n_lvl[i + 1], 0);
    check_table(in.p2r_ds[i], "p2r_ds[" + std::to_string(i) + "]", B, hw, 0);
  }
  for (size_t j = 0; j < 3; ++j) {
    const int64_t hw = strided(H, up_stride[j]) * strided(W, up_stride[j]);
    check_table(in.r2p_up[j], "r2p_up[" + std::to_string(j) + "]", B, n_lvl[3 - j], 0);
    check_table(in.p2r_up[j], "p2r_up[" + std::to_string(j) + "]", B, hw, 0);
  }
  if (in.labels.defined())
    KG_CHECK(in.labels.dim() == 2 && in.labels.size(0) == B && in.labels.size(1) == N &&
                 in.labels.dtype() == DType::i64,
             "KGposeNet: expected labels (", B, ", ", N, ") i64, got ", shape_or_undef(in.labels));

  // ---- Encoder: RGB stage, point stage + max-pool sample, fusion, short skip. ----
  Tensor rgb = cnn->pre(in.rgb);
  Tensor pt = rndla->pre(in.randla.features);
  Tensor pt_enc0;                 // layer-0 encoder output (the last decoder block's skip)
  std::array<Tensor, 4> pt_skip;  // fused point features at level i + 1
  std::array<Tensor, 4> rgbd_ds;  // RGB-D features at level i + 1
  for (size_t i = 0; i < 4; ++i) {
    const int ii = static_cast<int>(i);
    const Tensor rgb0 = cnn->ds_stage(ii, rgb);
    const Tensor enc = rndla->ds_stage(ii, pt, in.randla.xyz[i], in.randla.neigh_idx[i]);
    if (i == 0) pt_enc0 = enc;
    const Tensor sampled = RandlaNet::random_sample(enc, in.randla.sub_idx[i]);
    FusionOutput f = ds_fusion->at<FusionStage>(i)->forward(rgb0, sampled, in.r2p_ds[i], in.p2r_ds[i]);
    rgb = f.rgb;
    pt = f.pt;
    pt_skip[i] = f.pt;
    Tensor rgbd = f.rgbd;
    if (i > 0 && c.short_skips) {
      const Tensor prev = RandlaNet::random_sample(rgbd_ds[i - 1], in.randla.sub_idx[i]);
      rgbd = ds_short->at<PointAttention>(i - 1)->forward(rgbd, prev);
    }
    rgbd_ds[i] = rgbd;
  }

  // ---- Decoder: RGB stage, point upsampling + decoder block, fusion, short and long skips. ----
  Tensor rgbd_prev = rgbd_ds[3];
  for (size_t j = 0; j < 3; ++j) {
    const int jj = static_cast<int>(j);
    const size_t lvl = 3 - j;  // the level this stage runs at
    const Tensor rgb0 = cnn->up_stage(jj, rgb);
    const Tensor dec = rndla->up_stage(jj, pt_skip[lvl - 1], pt, in.randla.interp_idx[lvl]);
    FusionOutput f = up_fusion->at<FusionStage>(j)->forward(rgb0, dec, in.r2p_up[j], in.p2r_up[j]);
    rgb = f.rgb;
    pt = f.pt;
    Tensor rgbd = f.rgbd;
    if (c.short_skips) {
      const Tensor prev = RandlaNet::nearest_interpolation(rgbd_prev, in.randla.interp_idx[lvl]);
      rgbd = up_short->at<PointAttention>(j)->forward(rgbd, prev);
    }
    if (c.long_skips) rgbd = up_long->at<PointAttention>(j)->forward(rgbd, rgbd_ds[2 - j]);
    rgbd_prev = rgbd;
  }

  // ---- Last stage (no fusion, as FFB6D): full-resolution RGB and point features at all N points. ----
  const Tensor rgb_full = cnn->up_stage(3, rgb);  // (B, C, H', W')
  KG_CHECK(rgb_full.size(2) == H && rgb_full.size(3) == W, "KGposeNet: image size ", H, "x", W,
           " must be a multiple of 8 (the RGB decoder returns ", rgb_full.size(2), "x", rgb_full.size(3),
           ")");
  const Tensor pt_full = rndla->up_stage(3, pt_enc0, pt, in.randla.interp_idx[0]);  // (B, 64, N)
  const Tensor rgb_at_pts = gather_points(rgb_full.reshape({B, rgb_full.size(1), H * W}), in.choose);
  Tensor rgbd = mish((*final_bn)((*final_conv)(cat({pt_full, rgb_at_pts}, 1))));
  if (c.short_skips) {
    const Tensor prev = RandlaNet::nearest_interpolation(rgbd_prev, in.randla.interp_idx[0]);
    rgbd = final_short->forward(rgbd, prev);
  }

  KGposeOutputs out;
  out.rgbd = rgbd;
  out.seg_logits = seg_head->forward(rgbd);
  if (pixel_seg_head)
    out.pixel_seg_logits = pixel_seg_head->forward(rgb_full.reshape({B, rgb_full.size(1), H * W}));
  const Tensor offsets = keypoint_offsets_from_head(kp_head->forward(rgbd), c.num_keypoints);  // (B, N, K, 3)
  out.kp_offsets = offsets.permute({0, 2, 1, 3});
  const Tensor xyz = in.points.narrow(2, 0, 3);   // (B, N, 3), constant
  out.kp_votes = sub(xyz.unsqueeze(2), offsets);  // kp = p − offset (FFB6D's sign)
  out.kp_center = mean(out.kp_votes, {2});

  // ---- Pose branch on ground-truth labels (training) or predicted ones (inference). ----
  if (in.labels.defined()) {
    out.pose_labels = in.labels;
  } else {
    NoGradGuard ng;
    out.pose_labels = argmax(out.seg_logits, 1);
  }
  Tensor pooled;  // the paper's aggregated local graph feature, where its branch is built
  if (local_graph) {
    const Tensor model = model_keypoints_per_point(model_keypoints_, out.pose_labels);  // (B, N, K, 3)
    const Tensor kpg = kp_graph->forward(out.kp_votes, model);                          // (B, Ckg, N)
    const Tensor local = local_graph->forward(cat({rgbd, kpg}, 1), in.randla.interp_idx[0]);
    pooled = segment_pool(local, out.pose_labels, c.num_classes, c.pool_background);
  }
  ObjectPoseEncoder::Output obj;
  if (object_encoder && c.object_dense && in.dense_points.defined() && !is_training())
    obj = dense_object_pose(*object_encoder, in, out.pose_labels);
  else if (object_encoder)
    obj = object_encoder->forward(in.points, out.pose_labels);
  out.R = object_encoder ? obj.R : rotations_from_head(rot_head->forward(pooled));
  out.t = obj.t.defined() ? obj.t : translation_from_residual(out.kp_center, trans_head->forward(pooled));
  return out;
}

std::vector<std::vector<DetectedPose>> KGposeNet::predict(const KGposeInputs& in_given,
                                                          const PredictOptions& opt) const {
  NoGradGuard ng;
  KGposeInputs in = in_given;
  in.labels = Tensor();
  PredictOptions o = opt;
  if (o.solver == PoseSolver::keypoints && !o.model_keypoints.defined()) o.model_keypoints = model_keypoints_;
  return select_detections(forward(in), o);
}

std::optional<PoseSolver> find_pose_solver(const std::string& name) {
  if (name == "regression") return PoseSolver::regression;
  if (name == "keypoints") return PoseSolver::keypoints;
  return std::nullopt;
}

const char* pose_solver_choices() { return "regression (the paper's) or keypoints (least-squares fit)"; }

PoseSolver parse_pose_solver(const std::string& name) {
  const std::optional<PoseSolver> s = find_pose_solver(name);
  KG_CHECK(s.has_value(), "pose solver '", name, "': expected ", pose_solver_choices());
  return *s;
}

std::vector<std::vector<DetectedPose>> select_detections(const KGposeOutputs& out,
                                                         const PredictOptions& opt) {
  NoGradGuard ng;
  KG_CHECK(out.seg_logits.defined() && out.pose_labels.defined() && out.R.defined() && out.t.defined(),
           "select_detections: the outputs lack seg_logits, pose_labels, R or t");
  KG_CHECK(out.seg_logits.dim() == 3 && out.pose_labels.dim() == 2 &&
               out.pose_labels.size(0) == out.seg_logits.size(0) &&
               out.pose_labels.size(1) == out.seg_logits.size(2),
           "select_detections: seg_logits ", shape_str(out.seg_logits.shape()), " and pose_labels ",
           shape_str(out.pose_labels.shape()), " are not (B, C, N) and (B, N)");
  const int64_t B = out.seg_logits.size(0), C = out.seg_logits.size(1), N = out.seg_logits.size(2);
  const Tensor prob = softmax(out.seg_logits, 1).contiguous();
  const Tensor labels = out.pose_labels.contiguous();
  const float* pp = prob.data<float>();
  const int64_t* lp = labels.data<int64_t>();
  const bool by_keypoints = opt.solver == PoseSolver::keypoints;
  // In double: the keypoint solver's votes and model keypoints, or the regression solver's candidates.
  Tensor R, t, votes, model;
  int64_t K = 0;
  if (by_keypoints) {
    KG_CHECK(out.kp_votes.defined() && out.kp_votes.dim() == 4 && out.kp_votes.size(0) == B &&
                 out.kp_votes.size(1) == N && out.kp_votes.size(3) == 3,
             "select_detections: the keypoint solver needs kp_votes (B, N, K, 3), got ",
             out.kp_votes.defined() ? shape_str(out.kp_votes.shape()) : std::string("none"));
    K = out.kp_votes.size(2);
    KG_CHECK(opt.model_keypoints.defined() && opt.model_keypoints.dim() == 3 &&
                 opt.model_keypoints.size(0) == C && opt.model_keypoints.size(1) == K &&
                 opt.model_keypoints.size(2) == 3,
             "select_detections: the keypoint solver needs model keypoints (", C, ", ", K, ", 3), got ",
             opt.model_keypoints.defined() ? shape_str(opt.model_keypoints.shape()) : std::string("none"));
    votes = out.kp_votes.contiguous().to(DType::f64);
    model = opt.model_keypoints.contiguous().to(DType::f64);
  } else {
    R = out.R.contiguous().to(DType::f64);
    t = out.t.contiguous().to(DType::f64);
  }
  std::vector<std::vector<DetectedPose>> result(static_cast<size_t>(B));
  for (int64_t b = 0; b < B; ++b) {
    std::vector<int64_t> count(static_cast<size_t>(C), 0);
    std::vector<double> prob_sum(static_cast<size_t>(C), 0.0);
    // Keypoint solver: every class's votes summed in the same pass, (C, K, 3).
    std::vector<double> vote_sum(by_keypoints ? static_cast<size_t>(C * K * 3) : 0, 0.0);
    const double* vp = by_keypoints ? votes.data<double>() + b * N * K * 3 : nullptr;
    for (int64_t n = 0; n < N; ++n) {
      const int64_t l = lp[b * N + n];
      KG_CHECK(l >= 0 && l < C, "select_detections: label ", l, " outside [0, ", C, ")");
      ++count[static_cast<size_t>(l)];
      prob_sum[static_cast<size_t>(l)] += pp[(b * C + l) * N + n];
      if (by_keypoints)
        for (int64_t k = 0; k < K * 3; ++k) vote_sum[static_cast<size_t>(l * K * 3 + k)] += vp[n * K * 3 + k];
    }
    for (int64_t cls = 1; cls < C; ++cls) {
      const int64_t cnt = count[static_cast<size_t>(cls)];
      if (cnt < std::max<int64_t>(opt.min_points, 1)) continue;
      DetectedPose d;
      d.cls = cls;
      if (by_keypoints) {
        // Each keypoint's votes averaged over the segment, then the rigid fit of the model keypoints.
        std::vector<double> mean(vote_sum.begin() + cls * K * 3, vote_sum.begin() + (cls + 1) * K * 3);
        for (double& v : mean) v /= static_cast<double>(cnt);
        const RigidFit f = fit_rigid(model.data<double>() + cls * K * 3, mean.data(), K);
        d.R = f.R;
        d.t = f.t;
      } else {
        const ObjectPose sel = select_object_pose(R, t, labels, b, cls);
        const Tensor Rs = sel.R.contiguous(), ts = sel.t.contiguous();
        for (size_t k = 0; k < 9; ++k) d.R[k] = Rs.data<double>()[k];
        for (size_t k = 0; k < 3; ++k) d.t[k] = ts.data<double>()[k];
      }
      d.score = prob_sum[static_cast<size_t>(cls)] / static_cast<double>(cnt);
      d.num_points = cnt;
      result[static_cast<size_t>(b)].push_back(d);
    }
  }
  return result;
}

}  // namespace kg::nn::kgpose
