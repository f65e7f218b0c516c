// Batch loss assembly (see pose_loss.h): model-point subsamples, per-object pose selection, compute_losses.
#include "train/pose_loss.h"

#include <algorithm>
#include <filesystem>

#include "core/check.h"
#include "core/ops.h"
#include "core/random.h"
#include "data/ycb_classes.h"

namespace kg::train {

ModelPointTable::ModelPointTable(int64_t num_points, uint64_t seed) : num_points_(num_points), seed_(seed) {
  KG_CHECK(num_points >= 1, "ModelPointTable: data.n_model_points must be >= 1, got ", num_points);
}

void ModelPointTable::add(int64_t cls, const data::Points3& pts) {
  KG_CHECK(cls >= 1, "ModelPointTable: class id must be >= 1, got ", cls);
  const int64_t M = pts.rows();
  KG_CHECK(M >= 1, "ModelPointTable: class ", cls, " has no model point");
  Generator gen = Generator::derive(seed_, {static_cast<uint64_t>(cls)});
  std::vector<int64_t> pick(static_cast<size_t>(num_points_));
  if (M >= num_points_) {
    // Partial Fisher-Yates: the first num_points entries of a random permutation.
    std::vector<int64_t> perm(static_cast<size_t>(M));
    for (int64_t i = 0; i < M; ++i) perm[i] = i;
    for (int64_t i = 0; i < num_points_; ++i) {
      const int64_t j = i + static_cast<int64_t>(gen.randint(static_cast<uint64_t>(M - i)));
      std::swap(perm[i], perm[j]);
      pick[i] = perm[i];
    }
  } else {
    for (int64_t i = 0; i < num_points_; ++i)
      pick[i] = i < M ? i : static_cast<int64_t>(gen.randint(static_cast<uint64_t>(M)));
  }
  std::vector<float> v(static_cast<size_t>(num_points_ * 3));
  for (int64_t i = 0; i < num_points_; ++i)
    for (int k = 0; k < 3; ++k) v[i * 3 + k] = static_cast<float>(pts(pick[i], k));
  points_[cls] = from_vector<float>(v, {num_points_, 3});
}

const Tensor& ModelPointTable::points(int64_t cls) const {
  auto it = points_.find(cls);
  KG_CHECK(it != points_.end(), "rotation loss: class ", cls,
           " has no model points (models/<class>/points.xyz of ",
           cls >= 1 && cls <= data::kNumYcbObjects ? std::string(data::ycb_class_name(static_cast<int>(cls)))
                                                   : "?",
           " missing from the dataset root?)");
  return it->second;
}

std::vector<int64_t> ModelPointTable::classes() const {
  std::vector<int64_t> out;
  for (const auto& [c, t] : points_) out.push_back(c);
  return out;
}

ModelPointTable model_point_table(const data::YcbVideoDataset& ds, int64_t num_classes, int64_t num_points,
                                  uint64_t seed) {
  ModelPointTable table(num_points, seed);
  const data::ModelPaths& paths = ds.model_paths();
  const int64_t last = std::min<int64_t>(num_classes - 1, data::kNumYcbObjects);
  for (int64_t c = 1; c <= last; ++c) {
    if (!std::filesystem::exists(paths.points(static_cast<int>(c)))) continue;
    table.add(c, ds.model(static_cast<int>(c)).points);
  }
  return table;
}

LossInputs make_loss_inputs(const nn::kgpose::KGposeOutputs& out, const model::BatchTargets& tg,
                            const ModelPointTable& table, const std::vector<int64_t>& symmetric_ids,
                            int64_t rot_candidates) {
  KG_CHECK(rot_candidates >= 1, "pose loss: rot_candidates must be >= 1, got ", rot_candidates);
  KG_CHECK(out.R.defined() && out.R.dim() == 4, "pose loss: outputs.R must be (B, N, 3, 3)");
  const DType dt = out.R.dtype();
  const int64_t B = out.R.size(0), N = out.R.size(1);
  KG_CHECK(tg.labels.defined() && tg.labels.dim() == 2 && tg.labels.size(0) == B && tg.labels.size(1) == N,
           "pose loss: targets.labels must be (", B, ", ", N, "), got ",
           tg.labels.defined() ? shape_str(tg.labels.shape()) : std::string("undefined"));
  KG_CHECK(tg.cls_ids.defined() && tg.cls_ids.dim() == 2 && tg.cls_ids.size(0) == B,
           "pose loss: targets.cls_ids must be (", B, ", I)");
  const int64_t I = tg.cls_ids.size(1);
  KG_CHECK(tg.RTs.defined() && tg.RTs.dim() == 4 && tg.RTs.size(0) == B && tg.RTs.size(1) == I &&
               tg.RTs.size(2) == 3 && tg.RTs.size(3) == 4,
           "pose loss: targets.RTs must be (", B, ", ", I, ", 3, 4), got ",
           tg.RTs.defined() ? shape_str(tg.RTs.shape()) : std::string("undefined"));

  LossInputs in;
  in.labels = tg.labels;
  in.seg_logits = out.seg_logits;
  in.kp_offsets_pred = out.kp_offsets;
  in.kp_offsets_target = tg.kp_offsets.to(dt);
  in.t_pred = out.t;
  in.t_target = tg.point_t.to(dt);

  const Tensor labels = tg.labels.contiguous();
  const int64_t* lp = labels.data<int64_t>();
  const std::vector<int64_t> cls = tg.cls_ids.to_vector<int64_t>();
  const Tensor RTs = tg.RTs.to(dt);
  std::vector<Tensor> R_sel, R_gt, pts;
  std::vector<int64_t> obj_cls;
  for (int64_t b = 0; b < B; ++b) {
    for (int64_t i = 0; i < I; ++i) {
      const int64_t c = cls[b * I + i];
      if (c <= 0) continue;
      const int64_t* row = lp + b * N;
      if (std::find(row, row + N, c) == row + N) continue;  // the object got no sampled point
      const nn::kgpose::ObjectPose pose = nn::kgpose::select_object_pose(out.R, out.t, labels, b, c);
      const Tensor gt = RTs.select(0, b).select(0, i).slice(1, 0, 3);
      const Tensor model = table.points(c).to(dt);
      auto add_row = [&](const Tensor& R) {
        R_sel.push_back(R);
        R_gt.push_back(gt);
        pts.push_back(model);
        obj_cls.push_back(c);
      };
      add_row(pose.R);
      if (rot_candidates > 1) {
        std::vector<int64_t> others;
        for (int64_t n = 0; n < N; ++n)
          if (row[n] == c && n != pose.rotation_index) others.push_back(n);
        const int64_t extra = std::min<int64_t>(rot_candidates - 1, static_cast<int64_t>(others.size()));
        const Tensor Rb = out.R.select(0, b);
        for (int64_t j = 0; j < extra; ++j)
          add_row(Rb.select(0, others[static_cast<size_t>(j * static_cast<int64_t>(others.size()) / extra)]));
      }
    }
  }
  const int64_t O = static_cast<int64_t>(obj_cls.size());
  if (O == 0) {
    in.R_pred = zeros({0, 3, 3}, dt);  // rotation_loss gives 0
    in.R_gt = zeros({0, 3, 3}, dt);
    in.model_points = zeros({0, table.num_points(), 3}, dt);
  } else {
    in.R_pred = stack(R_sel, 0);
    in.R_gt = stack(R_gt, 0);
    in.model_points = stack(pts, 0);
  }
  in.symmetric = symmetric_flags(from_vector<int64_t>(obj_cls, {O}), symmetric_ids);
  return in;
}

LossTerms pose_losses(const nn::kgpose::KGposeOutputs& out, const model::BatchTargets& targets,
                      const ModelPointTable& table, const model::Config& cfg, int64_t epoch) {
  return compute_losses(
      make_loss_inputs(out, targets, table, cfg.data.symmetric_ids, cfg.train.rot_candidates),
      loss_weights(cfg.train, epoch));
}

Tensor object_crop_loss(const nn::kgpose::ObjectPoseEncoder& encoder, const data::CropBatch& crops,
                        const ModelPointTable& table, const std::vector<int64_t>& symmetric_ids, double mu,
                        std::map<std::string, double>& terms) {
  const int64_t K = crops.K, M = crops.M;
  const nn::kgpose::ObjectPoseEncoder::Output out = encoder.forward(
      from_vector<float>(crops.points, {K, M, 9}), from_vector<int64_t>(crops.labels, {K, M}));
  // Every point of a crop has its segment's output; the first point's stands for the crop.
  const Tensor R = out.R.narrow(1, 0, 1).reshape({K, 3, 3});
  std::vector<Tensor> model_points;
  for (int64_t c : crops.cls) model_points.push_back(table.points(c));
  const Tensor cls = from_vector<int64_t>(crops.cls, {K});
  const Tensor rot = rotation_loss(R, from_vector<float>(crops.R, {K, 3, 3}), stack(model_points, 0),
                                   symmetric_flags(cls, symmetric_ids));
  terms["crop_rot"] = rot.item();
  if (!out.t.defined()) return rot;
  const Tensor t = out.t.narrow(1, 0, 1).reshape({K, 3});
  const Tensor trans = div(sum(abs(sub(t, from_vector<float>(crops.t, {K, 3})))), static_cast<double>(K));
  terms["crop_t"] = trans.item();
  return add(rot, mul(trans, mu));
}

}  // namespace kg::train
