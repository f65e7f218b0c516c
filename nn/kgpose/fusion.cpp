#include "nn/kgpose/fusion.h"

#include <string>

#include "core/check.h"
#include "core/ops.h"

namespace kg::nn::kgpose {
namespace {

std::string shape_or_undef(const Tensor& t) {
  return t.defined() ? shape_str(t.shape()) : std::string("undefined");
}

void check_index_table(const Tensor& idx, const char* fn, const char* name, int64_t B, int64_t M,
                       const char* m_meaning) {
  KG_CHECK(idx.defined() && idx.dim() == 3, fn, ": expected ", name, " (B, ", m_meaning, ", K) i64, got ",
           shape_or_undef(idx));
  KG_CHECK(idx.dtype() == DType::i64, fn, ": expected ", name, " to be i64, got ", dtype_name(idx.dtype()));
  KG_CHECK(idx.size(0) == B && idx.size(1) == M && idx.size(2) >= 1, fn, ": expected ", name, " (", B, ", ",
           M, ", K >= 1) (", m_meaning, "), got ", shape_str(idx.shape()));
}

}  // namespace

Tensor pixel_to_point_max(const Tensor& rgb, const Tensor& r2p_idx) {
  KG_CHECK(rgb.defined() && rgb.dim() == 4, "pixel_to_point_max: expected rgb (B, C, H, W), got ",
           shape_or_undef(rgb));
  const int64_t B = rgb.size(0), C = rgb.size(1), HW = rgb.size(2) * rgb.size(3);
  KG_CHECK(r2p_idx.defined() && r2p_idx.dim() == 3,
           "pixel_to_point_max: expected r2p_idx (B, N, K) i64, got ", shape_or_undef(r2p_idx));
  check_index_table(r2p_idx, "pixel_to_point_max", "r2p_idx", B, r2p_idx.size(1), "N points");
  // gather_neighbors bounds-checks every value against H·W and throws kg::Error.
  const Tensor nbr = gather_neighbors(rgb.reshape({B, C, HW}), r2p_idx);  // (B, C, N, K)
  return max(nbr, 3).values;
}

Tensor point_to_pixel_max(const Tensor& pt, const Tensor& p2r_idx, int64_t H, int64_t W) {
  KG_CHECK(pt.defined() && pt.dim() == 3, "point_to_pixel_max: expected pt (B, C, N), got ",
           shape_or_undef(pt));
  KG_CHECK(H > 0 && W > 0, "point_to_pixel_max: expected positive H and W, got ", H, " x ", W);
  const int64_t B = pt.size(0), C = pt.size(1);
  check_index_table(p2r_idx, "point_to_pixel_max", "p2r_idx", B, H * W, "H·W pixels");
  const Tensor nbr = gather_neighbors(pt, p2r_idx);  // (B, C, H·W, K)
  return max(nbr, 3).values.reshape({B, C, H, W});
}

FusionStage::FusionStage(const FusionStageOptions& opt, Generator& gen) : opt_(opt) {
  KG_CHECK(opt.rgb_channels > 0 && opt.point_channels > 0 && opt.rgbd_channels > 0,
           "FusionStage: channel counts must be positive, got rgb ", opt.rgb_channels, ", point ",
           opt.point_channels, ", rgbd ", opt.rgbd_channels);
  const int64_t Cr = opt.rgb_channels, Cp = opt.point_channels;
  auto bn_opt = [&](int64_t c) {
    BatchNormBase::Options o;
    o.num_features = c;
    o.momentum = opt.bn_momentum;
    return o;
  };
  r2p_conv = register_module("r2p_conv", std::make_shared<Conv1d>(Conv1d::Options{Cr, Cp, 1, false}, gen));
  r2p_bn = register_module("r2p_bn", std::make_shared<BatchNorm1d>(bn_opt(Cp)));
  p2r_conv = register_module("p2r_conv", std::make_shared<Conv1d>(Conv1d::Options{Cp, Cr, 1, false}, gen));
  p2r_bn = register_module("p2r_bn", std::make_shared<BatchNorm1d>(bn_opt(Cr)));

  AttentionOptions ao;
  ao.reduction = opt.reduction;
  ao.spatial_kernel = opt.spatial_kernel;
  ao.bn_momentum = opt.bn_momentum;
  ao.x_channels = Cr;
  ao.y_channels = Cr;
  rgb_att = register_module("rgb_att", std::make_shared<ImageAttention>(ao, gen));
  ao.x_channels = Cp;
  ao.y_channels = Cp;
  pt_att = register_module("pt_att", std::make_shared<PointAttention>(ao, gen));

  rgbd_conv = register_module(
      "rgbd_conv", std::make_shared<Conv1d>(Conv1d::Options{Cp + Cr, opt.rgbd_channels, 1, false}, gen));
  rgbd_bn = register_module("rgbd_bn", std::make_shared<BatchNorm1d>(bn_opt(opt.rgbd_channels)));
}

FusionOutput FusionStage::forward(const Tensor& rgb, const Tensor& pt, const Tensor& r2p_idx,
                                  const Tensor& p2r_idx) const {
  KG_CHECK(rgb.defined() && rgb.dim() == 4 && rgb.size(1) == opt_.rgb_channels,
           "FusionStage: expected rgb (B, ", opt_.rgb_channels, ", H, W), got ", shape_or_undef(rgb));
  KG_CHECK(pt.defined() && pt.dim() == 3 && pt.size(1) == opt_.point_channels,
           "FusionStage: expected pt (B, ", opt_.point_channels, ", N), got ", shape_or_undef(pt));
  KG_CHECK(rgb.size(0) == pt.size(0), "FusionStage: batch sizes differ: rgb ", shape_str(rgb.shape()),
           ", pt ", shape_str(pt.shape()));
  const int64_t B = rgb.size(0), H = rgb.size(2), W = rgb.size(3), N = pt.size(2);
  check_index_table(r2p_idx, "FusionStage", "r2p_idx", B, N, "N points");

  // Both directions read the pre-fusion features (FFB6D); pool over the neighbours first, then project.
  const Tensor r2p = relu((*r2p_bn)((*r2p_conv)(pixel_to_point_max(rgb, r2p_idx))));  // (B, Cp, N)
  const Tensor p2r_pix = point_to_pixel_max(pt, p2r_idx, H, W).reshape({B, opt_.point_channels, H * W});
  const Tensor p2r = relu((*p2r_bn)((*p2r_conv)(p2r_pix))).reshape({B, opt_.rgb_channels, H, W});

  FusionOutput out;
  out.rgb = rgb_att->forward(rgb, p2r);
  out.pt = pt_att->forward(pt, r2p);
  // rgb' at each point's nearest pixel (column 0 of the kNN table, FFB6D's sorted order).
  const Tensor nearest = r2p_idx.select(2, 0).contiguous();  // (B, N)
  const Tensor rgb_at_pts = gather_points(out.rgb.reshape({B, opt_.rgb_channels, H * W}), nearest);
  out.rgbd = mish((*rgbd_bn)((*rgbd_conv)(cat({out.pt, rgb_at_pts}, 1))));
  return out;
}

}  // namespace kg::nn::kgpose
