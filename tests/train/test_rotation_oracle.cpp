// Oracle tests of orientation learning (the learning issue's split of the problem), on frames of the
// project's synthetic generator through the real data pipeline, targets, candidate selection, rotation loss
// and AdamW:
//  - the answer given: a rotation head fed each point's ground-truth R must drive the rotation loss to ~0
//  (the
//    path head -> 6D map -> selection -> loss -> targets -> optimiser is sound);
//  - the paper's pose branch (keypoint-graph embedding, local graph embedding, segment pooling, rotation
//  head)
//    fed the ground-truth keypoint votes and labels: does it learn R when its input carries all of it?
//  - the object-level encoder (nn/kgpose/object_encoder.h) on one class must learn orientation from the
//    segment's geometry alone, judged by the rotation error on held-out frames.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <vector>

#include "core/autograd/grad_mode.h"
#include "core/ops.h"
#include "data/sample.h"
#include "data/synth/dataset_writer.h"
#include "data/ycb_video.h"
#include "model/batch_tensors.h"
#include "model/config.h"
#include "model/net_factory.h"
#include "nn/kgpose/graph_embedding.h"
#include "nn/kgpose/heads.h"
#include "nn/kgpose/object_encoder.h"
#include "nn/kgpose/segment_pool.h"
#include "test_trainer_util.h"
#include "test_util.h"
#include "train/adamw.h"
#include "train/losses.h"
#include "train/pose_loss.h"

namespace kg::train {
namespace {

namespace fs = std::filesystem;

// A one-frame-per-sequence synthetic dataset at 160x120 (the demo's size), its frames preprocessed once.
struct OracleData {
  model::Config cfg;
  std::vector<model::BatchTensors> train, held_out;  // batches of 4 frames
  ModelPointTable table{64, 3};
};

OracleData make_data(const fs::path& root, const std::vector<int>& classes, int sequences, int held_out,
                     int objects_per_frame, uint64_t seed) {
  test::write_one_frame_scenes(root, classes, sequences, held_out, objects_per_frame, seed);

  OracleData d;
  d.cfg = model::load_config(fs::path(KG_SOURCE_DIR) / "configs/tiny.yaml",
                             {"data.root=" + root.string(), "data.image_width=160", "data.image_height=120"});
  auto batches = [&](const std::string& split) {
    const data::YcbVideoDataset ds(model::dataset_options(d.cfg, split, false));
    std::vector<model::BatchTensors> out;
    for (size_t i = 0; i + 4 <= ds.size(); i += 4) {
      std::vector<data::Sample> s;
      for (size_t j = i; j < i + 4; ++j) s.push_back(ds.get(j));
      out.push_back(model::batch_to_tensors(data::collate(std::move(s))));
    }
    return out;
  };
  d.train = batches("train");
  d.held_out = batches("keyframe");
  const data::YcbVideoDataset ds(model::dataset_options(d.cfg, "train", false));
  d.table = model_point_table(ds, d.cfg.model.n_classes, 64, 3);
  return d;
}

// The rotation loss of one batch's selected candidates (ADD; the classes used here are all asymmetric) and
// the angle (degrees) of each object's selected candidate to its truth.
struct RotationStep {
  Tensor loss;
  std::vector<double> angles;
};

RotationStep rotation_step(const Tensor& R, const model::BatchTargets& tg, const ModelPointTable& table) {
  nn::kgpose::KGposeOutputs out;
  out.R = R;
  out.t = zeros({R.size(0), R.size(1), 3});
  out.seg_logits = zeros({R.size(0), 2, R.size(1)});
  out.kp_offsets = tg.kp_offsets;
  out.pose_labels = tg.labels;
  const LossInputs in = make_loss_inputs(out, tg, table, {});
  RotationStep s;
  s.loss = rotation_loss(in.R_pred, in.R_gt, in.model_points, in.symmetric);
  NoGradGuard ng;
  const Tensor rel = matmul(in.R_pred.detach().transpose(1, 2), in.R_gt);  // (O, 3, 3)
  const std::vector<float> m = rel.contiguous().to_vector<float>();
  for (size_t o = 0; o + 9 <= m.size(); o += 9) {
    const double c = std::clamp((m[o] + m[o + 4] + m[o + 8] - 1.0) / 2.0, -1.0, 1.0);
    s.angles.push_back(std::acos(c) * 180.0 / M_PI);
  }
  return s;
}

double median(std::vector<double> v) {
  if (v.empty()) return NAN;
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2), v.end());
  return v[v.size() / 2];
}

// (B, N, 3, 3) per-point ground-truth rotations as (B, 9, N) features.
Tensor answer_features(const model::BatchTargets& tg) {
  const int64_t B = tg.point_R.size(0), N = tg.point_R.size(1);
  return tg.point_R.reshape({B, N, 9}).permute({0, 2, 1}).contiguous();
}

TEST(RotationOracle, AnswerGivenTheRotationLossCollapses) {
  kg::test::TempDir dir("rot_oracle_answer");
  const OracleData d = make_data(dir.path / "root", {2, 11, 15, 17}, 40, 8, 2, 5);
  ASSERT_EQ(d.train.size(), 8u);
  Generator gen(3);
  nn::kgpose::PointHead::Options ho;
  ho.in = 9;
  ho.hidden = {32, 32};
  ho.out = 6;
  nn::kgpose::PointHead head(ho, gen);
  AdamWOptions ao;
  ao.lr = 2e-3;
  AdamW opt(head.named_parameters(), ao);
  std::vector<double> losses;
  for (int step = 0; step < 300; ++step) {
    const model::BatchTensors& b = d.train[static_cast<size_t>(step) % d.train.size()];
    const RotationStep s = rotation_step(
        nn::kgpose::rotations_from_head(head.forward(answer_features(b.targets))), b.targets, d.table);
    opt.zero_grad();
    s.loss.backward();
    opt.step();
    losses.push_back(s.loss.item());
  }
  const double first = (losses[0] + losses[1] + losses[2] + losses[3]) / 4;
  double last = 0;
  for (size_t i = losses.size() - 16; i < losses.size(); ++i) last += losses[i] / 16;
  EXPECT_GT(first, 0.03) << "an untrained head should be far off";
  EXPECT_LT(last, 0.2 * first) << "first " << first << ", last " << last;
  // It read the answer rather than memorising the 32 training frames: held-out frames too.
  head.eval();
  std::vector<double> angles;
  for (const model::BatchTensors& b : d.held_out) {
    NoGradGuard ng;
    const RotationStep s = rotation_step(
        nn::kgpose::rotations_from_head(head.forward(answer_features(b.targets))), b.targets, d.table);
    angles.insert(angles.end(), s.angles.begin(), s.angles.end());
  }
  ASSERT_GE(angles.size(), 8u);
  EXPECT_LT(median(angles), 15.0);
}

// Held-out median rotation error (degrees) of the encoder's selected candidates.
double held_out_error(const nn::kgpose::ObjectPoseEncoder& enc, const OracleData& d) {
  NoGradGuard ng;
  std::vector<double> angles;
  for (const model::BatchTensors& b : d.held_out) {
    const Tensor R = enc.forward(b.inputs.points, b.targets.labels).R;
    const RotationStep s = rotation_step(R, b.targets, d.table);
    angles.insert(angles.end(), s.angles.begin(), s.angles.end());
  }
  return median(angles);
}

// One class (the drill, whose shape shows its orientation), one object a frame, ground-truth segments: the
// object-level encoder must learn the orientation of frames it has not seen.
TEST(RotationOracle, ObjectEncoderLearnsOrientationOfHeldOutFrames) {
  kg::test::TempDir dir("rot_oracle_encoder");
  const OracleData d = make_data(dir.path / "root", {15}, 176, 16, 1, 9);
  ASSERT_EQ(d.train.size(), 40u);
  Generator gen(4);
  nn::kgpose::ObjectPoseEncoder::Options eo;
  eo.widths = {32, 64, 128};
  eo.hidden = {64, 64};
  eo.num_classes = d.cfg.model.n_classes;
  nn::kgpose::ObjectPoseEncoder enc(eo, gen);
  AdamWOptions ao;
  ao.lr = 5e-4;  // 2e-3 learnt too, but erratically (143 -> 49 deg in 1,600 steps, docs/benchmarks.md)
  AdamW opt(enc.named_parameters(), ao);
  enc.eval();
  const double before = held_out_error(enc, d);
  enc.train();
  for (int step = 0; step < 1600; ++step) {
    const model::BatchTensors& b = d.train[static_cast<size_t>(step) % d.train.size()];
    const RotationStep s =
        rotation_step(enc.forward(b.inputs.points, b.targets.labels).R, b.targets, d.table);
    opt.zero_grad();
    s.loss.backward();
    opt.step();
  }
  enc.eval();
  const double after = held_out_error(enc, d);
  EXPECT_GT(before, 90.0) << "the untrained encoder should be far off";
  EXPECT_LT(after, 50.0) << "held-out median rotation error " << before << " -> " << after << " deg";
}

// The paper's pose branch at the small preset's widths on exact keypoint votes (every point of an object
// votes its true keypoints: point - true offset) and true labels; no RGB-D feature. Returns the held-out
// median rotation error (degrees) before and after `steps` steps.
struct PoseBranch : nn::Module {
  PoseBranch(int64_t classes, Generator& gen) : num_classes(classes) {
    kp_graph = register_module("kp_graph", std::make_shared<nn::kgpose::KeypointGraphEmbedding>(
                                               nn::kgpose::KeypointGraphEmbedding::Options{16}, gen));
    nn::kgpose::LocalGraphEmbedding::Options lo;
    lo.in = 16;
    lo.width = 16;
    lo.layers = 2;
    lo.k = 8;
    lo.out = 32;
    local = register_module("local", std::make_shared<nn::kgpose::LocalGraphEmbedding>(lo, gen));
    nn::kgpose::PointHead::Options ho;
    ho.in = 96;
    ho.hidden = {32, 32};
    ho.out = 6;
    head = register_module("head", std::make_shared<nn::kgpose::PointHead>(ho, gen));
  }
  Tensor forward(const model::BatchTensors& b, const Tensor& model_kps) const {
    const Tensor xyz = b.inputs.points.narrow(2, 0, 3);                                      // (B, N, 3)
    const Tensor votes = sub(xyz.unsqueeze(2), b.targets.kp_offsets.permute({0, 2, 1, 3}));  // (B, N, K, 3)
    const Tensor model = nn::kgpose::model_keypoints_per_point(model_kps, b.targets.labels);
    const Tensor h = local->forward(kp_graph->forward(votes, model), b.inputs.randla.interp_idx[0]);
    return nn::kgpose::rotations_from_head(
        head->forward(nn::kgpose::segment_pool(h, b.targets.labels, num_classes, false)));
  }
  int64_t num_classes;
  std::shared_ptr<nn::kgpose::KeypointGraphEmbedding> kp_graph;
  std::shared_ptr<nn::kgpose::LocalGraphEmbedding> local;
  std::shared_ptr<nn::kgpose::PointHead> head;
};

TEST(RotationOracle, PaperPoseBranchOnTrueKeypointVotes) {
  kg::test::TempDir dir("rot_oracle_branch");
  const OracleData d = make_data(dir.path / "root", {2, 11, 15, 17}, 104, 8, 2, 13);
  const data::YcbVideoDataset ds(model::dataset_options(d.cfg, "train", false));
  const Tensor model_kps = model::model_keypoints_tensor(ds, d.cfg.model.n_classes, d.cfg.model.n_keypoints);
  Generator gen(6);
  PoseBranch branch(d.cfg.model.n_classes, gen);
  AdamWOptions ao;
  ao.lr = 2e-3;
  AdamW opt(branch.named_parameters(), ao);
  auto held_out = [&] {
    NoGradGuard ng;
    branch.eval();
    std::vector<double> angles;
    for (const model::BatchTensors& b : d.held_out) {
      const RotationStep s = rotation_step(branch.forward(b, model_kps), b.targets, d.table);
      angles.insert(angles.end(), s.angles.begin(), s.angles.end());
    }
    branch.train();
    return median(angles);
  };
  const double before = held_out();
  for (int step = 0; step < 800; ++step) {
    const model::BatchTensors& b = d.train[static_cast<size_t>(step) % d.train.size()];
    const RotationStep s = rotation_step(branch.forward(b, model_kps), b.targets, d.table);
    opt.zero_grad();
    s.loss.backward();
    opt.step();
  }
  const double after = held_out();
  EXPECT_GT(before, 60.0);
  EXPECT_LT(after, 40.0) << "held-out median rotation error " << before << " -> " << after << " deg";
}

}  // namespace
}  // namespace kg::train
