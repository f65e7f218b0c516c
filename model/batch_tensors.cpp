#include "model/batch_tensors.h"

#include <string>

#include "core/check.h"

namespace kg::model {
namespace {

template <typename T>
Tensor tensor_of(const std::vector<T>& v, const Shape& shape, const std::string& field) {
  int64_t n = 1;
  for (int64_t s : shape) n *= s;
  KG_CHECK(static_cast<int64_t>(v.size()) == n, "batch_to_tensors: ", field, " has ", v.size(),
           " values, expected ", shape_str(shape), " = ", n);
  return from_vector(v, shape);
}

Tensor table_of(const data::IndexTable& t, int64_t B, const std::string& field) {
  KG_CHECK(t.rows >= 1 && t.cols >= 1, "batch_to_tensors: table ", field, " is empty (", t.rows, "x", t.cols,
           "); were the neighbour tables built?");
  return tensor_of(t.idx, {B, t.rows, t.cols}, field);
}

}  // namespace

BatchTensors batch_to_tensors(const data::Batch& batch) {
  const int64_t B = batch.size, H = batch.height, W = batch.width, N = batch.num_points;
  KG_CHECK(B >= 1 && H >= 1 && W >= 1 && N >= 1, "batch_to_tensors: empty batch (B ", B, ", ", H, "x", W,
           ", N ", N, ")");
  const data::Sample& d = batch.data;
  BatchTensors out;
  nn::kgpose::KGposeInputs& in = out.inputs;
  in.rgb = tensor_of(d.rgb, {B, 3, H, W}, "rgb");
  KG_CHECK(N > 0 && d.points.size() % static_cast<size_t>(B * N) == 0, "batch_to_tensors: points has ",
           d.points.size(), " values, not a multiple of B·N = ", B * N);
  const int64_t C = static_cast<int64_t>(d.points.size()) / (B * N);
  in.points = tensor_of(d.points, {B, N, C}, "points");
  in.choose = tensor_of(d.choose, {B, N}, "choose");
  in.randla.features = in.points.permute({0, 2, 1}).contiguous();
  const data::NeighbourTables& t = d.tables;
  for (size_t i = 0; i < 4; ++i) {
    const std::string s = "[" + std::to_string(i) + "]";
    const int64_t ni = t.cld_nei_idx[i].rows;
    in.randla.xyz.push_back(tensor_of(t.cld_xyz[i], {B, ni, 3}, "cld_xyz" + s));
    in.randla.neigh_idx.push_back(table_of(t.cld_nei_idx[i], B, "cld_nei_idx" + s));
    in.randla.sub_idx.push_back(table_of(t.cld_sub_idx[i], B, "cld_sub_idx" + s));
    in.randla.interp_idx.push_back(table_of(t.cld_interp_idx[i], B, "cld_interp_idx" + s));
    in.r2p_ds[i] = table_of(t.r2p_ds_nei_idx[i], B, "r2p_ds_nei_idx" + s);
    in.p2r_ds[i] = table_of(t.p2r_ds_nei_idx[i], B, "p2r_ds_nei_idx" + s);
  }
  for (size_t j = 0; j < 3; ++j) {
    const std::string s = "[" + std::to_string(j) + "]";
    in.r2p_up[j] = table_of(t.r2p_up_nei_idx[j], B, "r2p_up_nei_idx" + s);
    in.p2r_up[j] = table_of(t.p2r_up_nei_idx[j], B, "p2r_up_nei_idx" + s);
  }

  if (!d.dense_points.empty()) {
    in.dense_points = tensor_of(d.dense_points, {B, H * W, 9}, "dense_points");
    in.dense_nearest = tensor_of(d.dense_nearest, {B, H * W}, "dense_nearest");
  }

  BatchTargets& g = out.targets;
  const data::PoseTargets& pt = d.targets;
  g.labels = tensor_of(d.labels, {B, N}, "labels");
  in.labels = g.labels;
  KG_CHECK(!pt.cls_ids.empty() && pt.cls_ids.size() % static_cast<size_t>(B) == 0,
           "batch_to_tensors: cls_ids has ", pt.cls_ids.size(),
           " values, not a positive multiple of B = ", B);
  const int64_t I = static_cast<int64_t>(pt.cls_ids.size()) / B;
  KG_CHECK(pt.kp_targ_ofst.size() % static_cast<size_t>(B * N * 3) == 0,
           "batch_to_tensors: kp_targ_ofst has ", pt.kp_targ_ofst.size(),
           " values, not a multiple of B·N·3 = ", B * N * 3);
  const int64_t K = static_cast<int64_t>(pt.kp_targ_ofst.size()) / (B * N * 3);
  g.kp_offsets = tensor_of(pt.kp_targ_ofst, {B, N, K, 3}, "kp_targ_ofst").permute({0, 2, 1, 3}).contiguous();
  g.point_R = tensor_of(pt.point_R, {B, N, 3, 3}, "point_R");
  g.point_t = tensor_of(pt.point_t, {B, N, 3}, "point_t");
  g.RTs = tensor_of(pt.RTs, {B, I, 3, 4}, "RTs");
  g.cls_ids = tensor_of(pt.cls_ids, {B, I}, "cls_ids");
  g.inst_idx = tensor_of(pt.inst_idx, {B, N}, "inst_idx");
  if (!d.rgb_labels.empty()) g.pixel_labels = tensor_of(d.rgb_labels, {B, H * W}, "rgb_labels");
  return out;
}

}  // namespace kg::model
