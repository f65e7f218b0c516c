// The object-crop side stream of the object encoder (data/object_crops.h, train/crop_pretrain.h) and its
// dense inference path (DatasetOptions::dense_pixels, model.object_dense), on frames of the synthetic
// generator:
//  - crops are an instance's own pixels under its mask, in the camera frame of its pose;
//  - the dense pixel table names each pixel's nearest sampled point and each sampled point's own pixel;
//  - the encoder on the dense pixels equals the encoder on the sampled points when the pixels are those
//  points;
//  - the learning test: encoder-only steps on crops of one class learn the orientation of held-out frames,
//  and
//    the outputs of two renders of the object differ as the renders' poses do (they hardly do at
//    initialisation);
//  - the concurrent crop stream (train.object_crop_threads) learns on its own thread while the caller goes
//  on,
//    hands its weights over between two of its steps and reports its errors.
#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <map>
#include <thread>
#include <vector>

#include <Eigen/Geometry>

#include "core/autograd/grad_mode.h"
#include "core/ops.h"
#include "data/object_crops.h"
#include "data/sample.h"
#include "data/synth/dataset_writer.h"
#include "data/ycb_video.h"
#include "model/batch_tensors.h"
#include "model/config.h"
#include "model/net_factory.h"
#include "nn/kgpose/kgpose_net.h"
#include "nn/kgpose/object_encoder.h"
#include "test_trainer_util.h"
#include "test_util.h"
#include "train/crop_pretrain.h"
#include "train/losses.h"
#include "train/pose_loss.h"

namespace kg::train {
namespace {

namespace fs = std::filesystem;

// A one-frame-per-sequence synthetic dataset at 160x120 and the tiny config on it.
model::Config make_dataset(const fs::path& root, const std::vector<int>& classes, int sequences, int held_out,
                           int objects_per_frame, uint64_t seed,
                           const std::vector<std::string>& overrides = {}) {
  test::write_one_frame_scenes(root, classes, sequences, held_out, objects_per_frame, seed);
  std::vector<std::string> ov = {"data.root=" + root.string(), "data.image_width=160",
                                 "data.image_height=120"};
  ov.insert(ov.end(), overrides.begin(), overrides.end());
  return model::load_config(fs::path(KG_SOURCE_DIR) / "configs/tiny.yaml", ov);
}

double angle_deg(const Eigen::Matrix3d& a, const Eigen::Matrix3d& b) {
  const double c = std::clamp(((a.transpose() * b).trace() - 1.0) / 2.0, -1.0, 1.0);
  return std::acos(c) * 180.0 / M_PI;
}

Eigen::Matrix3d matrix_of(const float* r) {
  Eigen::Matrix3d m;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) m(i, j) = r[i * 3 + j];
  return m;
}

double median(std::vector<double> v) {
  if (v.empty()) return NAN;
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2), v.end());
  return v[v.size() / 2];
}

TEST(ObjectCrops, AreTheInstancesPixelsInTheCameraFrameOfTheirPose) {
  kg::test::TempDir dir("crops_extract");
  const model::Config cfg = make_dataset(dir.path / "root", {10, 15}, 6, 1, 2, 5);
  const data::YcbVideoDataset ds(model::dataset_options(cfg, "train", false));
  data::ObjectCropOptions co;
  co.max_points = 300;
  const std::vector<data::ObjectCrop> crops = data::extract_object_crops(ds, co, 1);
  ASSERT_GE(crops.size(), 8u) << "5 training frames of 2 objects";
  EXPECT_EQ(crops.size(), data::extract_object_crops(ds, co, 1).size());
  for (const data::ObjectCrop& c : crops) {
    ASSERT_TRUE(c.cls == 10 || c.cls == 15) << c.cls;
    ASSERT_GE(c.size(), co.min_points);
    ASSERT_LE(c.size(), co.max_points);
    // Every point, taken back to the object frame, lies on the model's surface: within 1.5 cm of one of its
    // 2,620 points (the median is 4-7 mm: their spacing and the generator's depth noise).
    const data::Points3& model = ds.model(static_cast<int>(c.cls)).points;
    const Eigen::Matrix3d R = matrix_of(c.R);
    const Eigen::Vector3d t(c.t[0], c.t[1], c.t[2]);
    int64_t near = 0;
    for (int64_t p = 0; p < c.size(); ++p) {
      const float* x = c.points.data() + 9 * p;
      const Eigen::Vector3d q = R.transpose() * (Eigen::Vector3d(x[0], x[1], x[2]) - t);
      double best = 1e9;
      for (Eigen::Index m = 0; m < model.rows(); ++m)
        best = std::min(best, (model.row(m).transpose() - q).norm());
      near += best < 0.015;
      EXPECT_GE(x[3], 0.f);  // rgb / 255
      EXPECT_LE(x[3], 1.f);
    }
    EXPECT_GE(static_cast<double>(near), 0.95 * static_cast<double>(c.size())) << "class " << c.cls;
  }
}

TEST(ObjectCrops, SampleDrawsWholeCropsAndRejectsBadCounts) {
  std::vector<data::ObjectCrop> crops(2);
  for (int k = 0; k < 2; ++k) {
    crops[k].cls = 3 + k;
    crops[k].R[0] = crops[k].R[4] = crops[k].R[8] = 1.f;
    crops[k].t[2] = 1.f + static_cast<float>(k);
    for (int p = 0; p < 3 + k; ++p)
      for (int j = 0; j < 9; ++j) crops[k].points.push_back(static_cast<float>(100 * k + p));
  }
  Generator gen(2);
  const data::CropBatch b = data::sample_object_crops(crops, 5, 7, gen);
  ASSERT_EQ(b.points.size(), 5u * 7u * 9u);
  for (int64_t k = 0; k < 5; ++k) {
    const int64_t c = b.cls[static_cast<size_t>(k)];
    ASSERT_TRUE(c == 3 || c == 4);
    EXPECT_FLOAT_EQ(b.t[static_cast<size_t>(k * 3 + 2)], c == 3 ? 1.f : 2.f);
    std::vector<int> seen(5, 0);
    for (int64_t m = 0; m < 7; ++m) {
      EXPECT_EQ(b.labels[static_cast<size_t>(k * 7 + m)], c);
      const float v = b.points[static_cast<size_t>((k * 7 + m) * 9)] - 100.f * static_cast<float>(c - 3);
      ASSERT_GE(v, 0.f);
      ASSERT_LT(v, static_cast<float>(c));  // a point of this crop
      seen[static_cast<size_t>(v)] = 1;
    }
    // 7 draws over 3 or 4 points: a permutation repeated, so every point appears.
    int distinct = 0;
    for (int s : seen) distinct += s;
    EXPECT_EQ(distinct, c);
  }
  EXPECT_THROW(data::sample_object_crops({}, 1, 1, gen), Error);
  EXPECT_THROW(data::sample_object_crops(crops, 0, 1, gen), Error);
  EXPECT_THROW(data::sample_object_crops(crops, 1, 0, gen), Error);
}

// train.object_crop_cut: a cut crop keeps the points on one side of a line across the image plane, at least
// (1 - cut) of them; about half the crops are cut; cut = 0 draws what the sampler drew before the option.
TEST(ObjectCrops, SampleWithACutKeepsOneSideOfALine) {
  std::vector<data::ObjectCrop> crops(1);
  crops[0].cls = 5;
  crops[0].R[0] = crops[0].R[4] = crops[0].R[8] = 1.f;
  constexpr int P = 100;
  for (int p = 0; p < P; ++p) {  // points on a line along x, 1 mm apart; the 4th column holds the index
    const float row[9] = {0.001f * static_cast<float>(p), 0.f, 1.f, static_cast<float>(p), 0, 0, 0, 0, 0};
    crops[0].points.insert(crops[0].points.end(), row, row + 9);
  }
  constexpr int64_t K = 200;
  Generator gen(7);
  const data::CropBatch b = data::sample_object_crops(crops, K, P, gen, 0.5);
  int cut = 0, whole = 0;
  for (int64_t k = 0; k < K; ++k) {
    std::vector<int> seen(P, 0);
    for (int64_t m = 0; m < P; ++m)
      seen[static_cast<size_t>(b.points[static_cast<size_t>((k * P + m) * 9 + 3)])] = 1;
    int n = 0, first = P, last = -1;
    for (int p = 0; p < P; ++p)
      if (seen[static_cast<size_t>(p)]) ++n, first = std::min(first, p), last = std::max(last, p);
    ASSERT_GT(n, P / 2) << "crop " << k << " lost more than the cut";
    ASSERT_EQ(last - first + 1, n) << "crop " << k << ": the kept points are not one side of a line";
    ASSERT_TRUE(first == 0 || last == P - 1) << "crop " << k;
    (n == P ? whole : cut) += 1;
  }
  EXPECT_GT(cut, K / 4);
  EXPECT_GT(whole, K / 4);
  // cut = 0 is the sampler without the option, draw for draw.
  Generator g1(3), g2(3);
  const data::CropBatch x = data::sample_object_crops(crops, 8, 16, g1);
  const data::CropBatch y = data::sample_object_crops(crops, 8, 16, g2, 0.0);
  EXPECT_EQ(x.points, y.points);
  EXPECT_EQ(g1.uniform(), g2.uniform());
  EXPECT_THROW(data::sample_object_crops(crops, 1, 1, gen, 1.0), Error);
  EXPECT_THROW(data::sample_object_crops(crops, 1, 1, gen, -0.1), Error);
}

TEST(DensePixels, NameTheNearestSampledPointAndEachPointsOwnPixel) {
  kg::test::TempDir dir("dense_pixels");
  const model::Config cfg = make_dataset(dir.path / "root", {15}, 2, 1, 1, 6,
                                         {"model.object_encoder=[8]", "model.object_dense=true"});
  const data::DatasetOptions opt = model::dataset_options(cfg, "keyframe", false);
  ASSERT_TRUE(opt.dense_pixels);
  EXPECT_FALSE(model::dataset_options(cfg, "train", true).dense_pixels)
      << "training frames need no dense pixels";
  const data::YcbVideoDataset ds(opt);
  const data::Sample s = ds.get(0);
  const int64_t HW = s.height * s.width, N = s.num_points;
  ASSERT_EQ(static_cast<int64_t>(s.dense_points.size()), HW * 9);
  ASSERT_EQ(static_cast<int64_t>(s.dense_nearest.size()), HW);
  for (int64_t n = 0; n < N; ++n) {
    const int64_t pix = s.choose[static_cast<size_t>(n)];
    const int64_t own = s.dense_nearest[static_cast<size_t>(pix)];
    if (own < 0) {  // a point at a hole-filled pixel: no dense point there
      EXPECT_EQ(s.dense_points[static_cast<size_t>(pix * 9 + 2)], 0.f);
      continue;
    }
    // A pixel sampled twice names one of its two points; both are the same pixel.
    EXPECT_EQ(s.choose[static_cast<size_t>(own)], pix);
    // The same pixel: its colour and normal; its xyz from the measured depth, near the filled (blurred) one.
    for (int k = 3; k < 9; ++k)
      EXPECT_EQ(s.dense_points[static_cast<size_t>(pix * 9 + k)], s.points[static_cast<size_t>(n * 9 + k)]);
    for (int k = 0; k < 3; ++k)
      EXPECT_NEAR(s.dense_points[static_cast<size_t>(pix * 9 + k)], s.points[static_cast<size_t>(n * 9 + k)],
                  0.1);
  }
  std::vector<char> sampled(static_cast<size_t>(HW), 0);
  for (int64_t c : s.choose) sampled[static_cast<size_t>(c)] = 1;
  int64_t valid = 0;
  for (int64_t pix = 0; pix < HW; pix += 7) {  // brute force on every 7th pixel
    const float* q = s.dense_points.data() + 9 * pix;
    const int64_t near = s.dense_nearest[static_cast<size_t>(pix)];
    if (q[2] <= 0) {
      EXPECT_EQ(near, -1);
      continue;
    }
    ++valid;
    if (sampled[static_cast<size_t>(pix)]) continue;  // its own point (above)
    ASSERT_GE(near, 0);
    auto d2 = [&](int64_t n) {
      const float* p = s.points.data() + 9 * n;
      return (p[0] - q[0]) * (p[0] - q[0]) + (p[1] - q[1]) * (p[1] - q[1]) + (p[2] - q[2]) * (p[2] - q[2]);
    };
    float best = 1e30f;
    for (int64_t n = 0; n < N; ++n) best = std::min(best, d2(n));
    EXPECT_LE(d2(near), best * (1 + 1e-5f) + 1e-12f);
  }
  EXPECT_GT(valid, HW / 7 / 2);
}

TEST(DensePixels, EncoderOnThePixelsOfTheSampledPointsEqualsTheEncoderOnThePoints) {
  kg::test::TempDir dir("dense_equal");
  const model::Config cfg = make_dataset(dir.path / "root", {10, 15}, 2, 1, 2, 8,
                                         {"model.object_encoder=[16,16]", "model.object_translation=true",
                                          "model.object_dense=true", "data.n_points=1024"});
  const data::YcbVideoDataset ds(model::dataset_options(cfg, "keyframe", false));
  data::Sample s = ds.get(0);
  // Dense pixels that are exactly the sampled points, each pixel once: the segments then have the same
  // points.
  const int64_t HW = s.height * s.width;
  std::fill(s.dense_points.begin(), s.dense_points.end(), 0.f);
  std::fill(s.dense_nearest.begin(), s.dense_nearest.end(), -1);
  std::vector<char> used(static_cast<size_t>(HW), 0);
  for (int64_t n = 0; n < s.num_points; ++n) {
    const int64_t pix = s.choose[static_cast<size_t>(n)];
    ASSERT_FALSE(used[static_cast<size_t>(pix)]) << "1,024 of ~19,000 valid pixels are drawn without repeats";
    used[static_cast<size_t>(pix)] = 1;
    std::copy_n(s.points.data() + 9 * n, 9, s.dense_points.data() + 9 * pix);
    s.dense_nearest[static_cast<size_t>(pix)] = n;
  }
  std::vector<data::Sample> one;
  one.push_back(s);
  model::BatchTensors bt = model::batch_to_tensors(data::collate(std::move(one)));
  ASSERT_TRUE(bt.inputs.dense_points.defined());
  Generator gen(3);
  auto net = model::make_net(cfg, gen);
  net->eval();
  NoGradGuard ng;
  const nn::kgpose::ObjectPoseEncoder& enc = *net->object_encoder;
  const nn::kgpose::KGposeOutputs dense = net->forward(bt.inputs);
  const nn::kgpose::ObjectPoseEncoder::Output sparse = enc.forward(bt.inputs.points, dense.pose_labels);
  // The same segments of the same points: equal up to the order of the sums, at every object point (every
  // segment has pixels, so the sampled points are not encoded again: background points get the identity).
  const int64_t N = dense.pose_labels.size(1);
  const Tensor fg = gt(dense.pose_labels.to(DType::f32), 0.0).to(DType::f32);  // (1, N)
  ASSERT_GT(sum(fg).item(), 0);
  EXPECT_LT(max(abs(mul(sub(dense.R, sparse.R), fg.reshape({1, N, 1, 1})))).item(), 1e-5);
  EXPECT_LT(max(abs(mul(sub(dense.t, sparse.t), fg.reshape({1, N, 1})))).item(), 1e-5);
  const Tensor bg = mul(sub(fg, 1.0), -1.0);
  const Tensor eye = from_vector<float>({1, 0, 0, 0, 1, 0, 0, 0, 1}, {1, 1, 3, 3});
  EXPECT_LT(max(abs(mul(sub(dense.R, eye), bg.reshape({1, N, 1, 1})))).item(), 1e-7);
  // Without the dense pixels (or in training mode) the network takes the sampled points.
  bt.inputs.dense_points = Tensor();
  bt.inputs.dense_nearest = Tensor();
  EXPECT_LT(max(abs(sub(net->forward(bt.inputs).R, sparse.R))).item(), 1e-6);
}

// Held-out crops' encoder output rotations (one per crop, all points of a crop: the inference density).
std::vector<Eigen::Matrix3d> predict_crops(const nn::kgpose::ObjectPoseEncoder& enc,
                                           const std::vector<data::ObjectCrop>& crops) {
  NoGradGuard ng;
  std::vector<Eigen::Matrix3d> out;
  for (const data::ObjectCrop& c : crops) {
    const int64_t P = c.size();
    const Tensor R = enc.forward(from_vector<float>(c.points, {1, P, 9}),
                                 full({1, P}, static_cast<double>(c.cls), DType::i64))
                         .R;
    const std::vector<float> r = R.narrow(1, 0, 1).contiguous().to_vector<float>();
    out.push_back(matrix_of(r.data()));
  }
  return out;
}

struct CropScores {
  double error = 0;        // median angle to the truth, degrees
  double out_spread = 0;   // median angle between the outputs of two held-out renders
  double true_spread = 0;  // median angle between their true rotations
  double agreement = 0;    // median |angle(R̂_i, R̂_j) - angle(R_i, R_j)| over the pairs
};

CropScores score(const nn::kgpose::ObjectPoseEncoder& enc, const std::vector<data::ObjectCrop>& crops) {
  const std::vector<Eigen::Matrix3d> P = predict_crops(enc, crops);
  std::vector<double> err, out, truth, agree;
  for (size_t i = 0; i < crops.size(); ++i) {
    err.push_back(angle_deg(P[i], matrix_of(crops[i].R)));
    for (size_t j = i + 1; j < crops.size(); ++j) {
      const double o = angle_deg(P[i], P[j]), g = angle_deg(matrix_of(crops[i].R), matrix_of(crops[j].R));
      out.push_back(o);
      truth.push_back(g);
      agree.push_back(std::abs(o - g));
    }
  }
  return {median(err), median(out), median(truth), median(agree)};
}

// The frames of make_dataset() with the encoder of their config: the training split, the held-out crops, the
// model-point table and a new network (its encoder in eval mode).
struct EncoderOnCrops {
  model::Config cfg;
  data::YcbVideoDataset train_ds, test_ds;
  std::vector<data::ObjectCrop> held_out;
  ModelPointTable table;
  std::shared_ptr<nn::kgpose::KGposeNet> net;
  explicit EncoderOnCrops(model::Config c)
      : cfg(std::move(c)),
        train_ds(model::dataset_options(cfg, "train", true)),
        test_ds(model::dataset_options(cfg, "keyframe", false)),
        held_out(data::extract_object_crops(test_ds, {}, 2)),
        table(model_point_table(train_ds, cfg.model.n_classes, 64, 3)) {
    Generator gen(4);
    net = model::make_net(cfg, gen);
    net->object_encoder->eval();
  }
  nn::kgpose::ObjectPoseEncoder& encoder() { return *net->object_encoder; }
};

// The suite's learning test: one class (the drill, whose shape shows its orientation), one object a frame,
// encoder-only steps on ground-truth crops of the training frames (train.object_crop_pretrain_steps). Judged
// on the crops of held-out frames: the rotation error falls clearly, and the outputs for two different
// renders differ as their true rotations do (sensitivity); at initialisation they hardly differ.
TEST(CropPretraining, LearnsTheOrientationOfHeldOutFramesOfOneClass) {
  kg::test::TempDir dir("crop_pretrain");
  model::Config cfg =
      make_dataset(dir.path / "root", {15}, 240, 24, 1, 9,
                   {"model.object_encoder=[32,64,128]", "model.rot_hidden=[64,64]",
                    "model.object_translation=true", "train.object_crops=32", "train.object_crop_points=128",
                    "train.object_crop_pretrain_steps=1500", "train.object_encoder_lr=1e-3"});
  EncoderOnCrops e(cfg);
  const std::vector<data::ObjectCrop> train = data::extract_object_crops(e.train_ds, {}, 1);
  const std::vector<data::ObjectCrop>& held_out = e.held_out;
  ASSERT_GE(train.size(), 200u);
  ASSERT_GE(held_out.size(), 20u);
  nn::kgpose::ObjectPoseEncoder& enc = e.encoder();
  const CropScores before = score(enc, held_out);
  enc.train();
  const std::vector<CropPretrainRecord> rec = pretrain_object_encoder(enc, train, e.table, cfg, 5, 300);
  enc.eval();
  const CropScores after = score(enc, held_out);
  ASSERT_EQ(rec.size(), 5u);
  std::printf(
      "held-out median rotation error %.1f -> %.1f deg; output spread %.1f -> %.1f deg (true %.1f), "
      "pairwise disagreement %.1f -> %.1f deg; crop loss %.4f -> %.4f; %.1f s\n",
      before.error, after.error, before.out_spread, after.out_spread, after.true_spread, before.agreement,
      after.agreement, rec.front().rot, rec.back().rot, rec.back().seconds);
  EXPECT_GT(before.error, 80.0) << "the untrained encoder should be far off";
  EXPECT_LT(after.error, 40.0);
  EXPECT_LT(before.out_spread, 0.5 * before.true_spread)
      << "untrained outputs should hardly depend on the render";
  EXPECT_GT(after.out_spread, 0.6 * after.true_spread);
  EXPECT_LT(after.agreement, 0.5 * before.agreement);
  EXPECT_LT(rec.back().rot, 0.7 * rec.front().rot);
}

// The stream on a thread of its own: the caller's encoder is untouched until sync_into(), which gives it the
// stream's weights of that moment; it has then learnt (held-out error falls), one record per `every` steps.
TEST(ConcurrentCropStream, LearnsOnItsOwnThreadAndHandsOverItsWeights) {
  kg::test::TempDir dir("crop_stream");
  model::Config cfg = make_dataset(
      dir.path / "root", {15}, 120, 16, 1, 11,
      {"model.object_encoder=[32,64,128]", "model.rot_hidden=[64,64]", "model.object_translation=true",
       "train.object_crops=32", "train.object_crop_points=128", "train.object_encoder_lr=1e-3"});
  EncoderOnCrops e(cfg);
  const std::vector<data::ObjectCrop>& held_out = e.held_out;
  ASSERT_GE(held_out.size(), 12u);
  nn::kgpose::ObjectPoseEncoder& enc = e.encoder();
  const TensorMap initial_copy = [&] {  // state_dict() shares the parameters' storage
    TensorMap m;
    for (const auto& [k, v] : enc.state_dict()) m.emplace(k, v.clone());
    return m;
  }();
  const double before = score(enc, held_out).error;
  constexpr int64_t kSteps = 1200;
  {
    ConcurrentCropStream stream(enc, data::extract_object_crops(e.train_ds, {}, 1), e.table, cfg, 5, 1, 200);
    const auto start = std::chrono::steady_clock::now();
    while (stream.steps() < kSteps) {
      ASSERT_LT(std::chrono::steady_clock::now() - start, std::chrono::minutes(3))
          << stream.steps() << " steps";
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    EXPECT_TRUE(test::same_tensors(enc.state_dict(), initial_copy))
        << "the caller's encoder changed before sync_into";
    stream.sync_into(enc);
    const int64_t at_sync = stream.steps();
    stream.stop();
    EXPECT_GE(stream.steps(), at_sync);
    const std::vector<CropPretrainRecord> rec = stream.take_records();
    ASSERT_GE(rec.size(), static_cast<size_t>(kSteps / 200));
    EXPECT_EQ(rec.front().step, 200);
    EXPECT_LT(rec.back().rot, 0.8 * rec.front().rot);
    EXPECT_TRUE(stream.take_records().empty());
  }
  EXPECT_FALSE(test::same_tensors(enc.state_dict(), initial_copy));
  const double after = score(enc, held_out).error;
  std::printf("concurrent stream, %lld+ steps: held-out median rotation error %.1f -> %.1f deg\n",
              static_cast<long long>(kSteps), before, after);
  EXPECT_GT(before, 80.0);
  EXPECT_LT(after, 0.6 * before);
}

TEST(ConcurrentCropStream, ReportsTheErrorOfItsThread) {
  kg::test::TempDir dir("crop_stream_error");
  model::Config cfg =
      make_dataset(dir.path / "root", {15}, 8, 2, 1, 12,
                   {"model.object_encoder=[8]", "train.object_crops=4", "train.object_crop_points=16"});
  const data::YcbVideoDataset train_ds(model::dataset_options(cfg, "train", true));
  std::vector<data::ObjectCrop> crops = data::extract_object_crops(train_ds, {}, 1);
  ASSERT_FALSE(crops.empty());
  for (data::ObjectCrop& c : crops) std::fill(c.points.begin(), c.points.end(), NAN);  // a non-finite loss
  const ModelPointTable table = model_point_table(train_ds, cfg.model.n_classes, 16, 3);
  Generator gen(4);
  auto net = model::make_net(cfg, gen);
  ConcurrentCropStream stream(*net->object_encoder, std::move(crops), table, cfg, 5, 1);
  const auto start = std::chrono::steady_clock::now();
  bool thrown = false;
  while (!thrown && std::chrono::steady_clock::now() - start < std::chrono::seconds(60)) {
    try {
      stream.sync_into(*net->object_encoder);
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    } catch (const Error& e) {
      thrown = true;
      EXPECT_NE(std::string(e.what()).find("non-finite loss"), std::string::npos) << e.what();
    }
  }
  EXPECT_TRUE(thrown) << "sync_into never reported the thread's error";
  EXPECT_THROW(stream.stop(), Error);
  EXPECT_EQ(stream.steps(), 0);
}

TEST(ObjectCropConfig, NeedsTheEncoderAndPositiveCounts) {
  const fs::path cfg = fs::path(KG_SOURCE_DIR) / "configs/tiny.yaml";
  EXPECT_THROW(model::load_config(cfg, {"train.object_crops=8"}), Error);  // no model.object_encoder
  EXPECT_THROW(model::load_config(cfg, {"model.object_encoder=[8]", "train.object_crops=-1"}), Error);
  EXPECT_THROW(model::load_config(
                   cfg, {"model.object_encoder=[8]", "train.object_crops=8", "train.object_crop_points=0"}),
               Error);
  EXPECT_THROW(model::load_config(cfg, {"model.object_encoder=[8]", "train.object_crop_pretrain_steps=10"}),
               Error);
  EXPECT_NO_THROW(
      model::load_config(cfg, {"model.object_encoder=[8]", "train.object_crops=8",
                               "train.object_crop_pretrain_steps=10", "model.object_dense=true"}));
  // The concurrent stream: crops, no pose loss into the encoder, not deterministic.
  const std::vector<std::string> stream = {"model.object_encoder=[8]",    "train.object_crops=8",
                                           "train.object_crop_threads=1", "train.delta_first=0",
                                           "train.delta_second=0",        "train.deterministic=false"};
  EXPECT_NO_THROW(model::load_config(cfg, stream));
  auto with = [&](const std::string& more) {
    std::vector<std::string> v = stream;
    v.push_back(more);
    return v;
  };
  for (const char* bad : {"train.object_crops=0", "train.delta_second=1", "train.deterministic=true",
                          "train.object_crop_threads=-1"}) {
    try {
      model::load_config(cfg, with(bad));
      ADD_FAILURE() << bad << " was accepted";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("train.object_crop"), std::string::npos)
          << bad << ": " << e.what();
    }
  }
  // The segmentation loss's class balance is a power in [0, 1].
  EXPECT_THROW(model::load_config(cfg, {"train.seg_class_balance=1.5"}), Error);
  EXPECT_THROW(model::load_config(cfg, {"train.seg_class_balance=-0.1"}), Error);
  EXPECT_THROW(model::load_config(cfg, {"train.object_crop_cut=1"}), Error);
  EXPECT_NO_THROW(model::load_config(cfg, {"train.object_crop_cut=0.3"}));
  EXPECT_EQ(loss_weights(model::load_config(cfg, {"train.seg_class_balance=0.5"}).train, 0).seg_class_balance,
            0.5);
}

}  // namespace
}  // namespace kg::train
