// Single-frame inference: the raw-frame preprocessing equals the dataset's, the split-out selection equals
// KGposeNet::predict, kgpose_infer writes JSON + overlay, and bad inputs name the file.
#include <gtest/gtest.h>

#include <cmath>

#include <Eigen/Dense>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "core/atomic_file.h"
#include "core/autograd/grad_mode.h"
#include "data/image_io.h"
#include "data/sample.h"
#include "data/ycb_meta.h"
#include "data/ycb_split.h"
#include "nn/kgpose/kgpose_net.h"
#include "eval/frame_preprocess.h"
#include "eval/infer_runner.h"
#include "model_fixture.h"
#include "train/batch_tensors.h"

using namespace kg;
using namespace kg::eval;
namespace fs = std::filesystem;
namespace mt = kg::eval::model_test;

namespace {

data::FrameId first_val_frame() {
  return data::read_split_list(mt::synth_root() / "image_sets" / "val.txt").at(0);
}

void expect_same_sample(const data::Sample& a, const data::Sample& b) {
  EXPECT_EQ(a.height, b.height);
  EXPECT_EQ(a.width, b.width);
  EXPECT_EQ(a.valid_depth_pixels, b.valid_depth_pixels);
  EXPECT_EQ(a.filled_depth_pixels, b.filled_depth_pixels);
  EXPECT_LT((a.K - b.K).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_EQ(a.choose, b.choose);
  EXPECT_EQ(a.points, b.points);
  EXPECT_EQ(a.rgb, b.rgb);
  for (size_t i = 0; i < 4; ++i) {
    EXPECT_EQ(a.tables.cld_xyz[i], b.tables.cld_xyz[i]) << i;
    EXPECT_EQ(a.tables.cld_nei_idx[i].idx, b.tables.cld_nei_idx[i].idx) << i;
    EXPECT_EQ(a.tables.cld_interp_idx[i].idx, b.tables.cld_interp_idx[i].idx) << i;
    EXPECT_EQ(a.tables.r2p_ds_nei_idx[i].idx, b.tables.r2p_ds_nei_idx[i].idx) << i;
    EXPECT_EQ(a.tables.p2r_ds_nei_idx[i].idx, b.tables.p2r_ds_nei_idx[i].idx) << i;
  }
  for (size_t j = 0; j < 3; ++j) EXPECT_EQ(a.tables.r2p_up_nei_idx[j].idx, b.tables.r2p_up_nei_idx[j].idx) << j;
}

}  // namespace

TEST(FramePreprocess, MatchesTheDatasetAtFullAndHalfScale) {
  const data::FrameId id = first_val_frame();
  const data::FramePaths paths = data::frame_paths(mt::synth_root(), id);
  const RgbdImages im = read_rgbd_images(paths.color, paths.depth);
  const data::YcbMeta meta = data::read_ycb_meta(paths.meta);
  for (double scale : {1.0, 0.5}) {
    data::DatasetOptions opt = train::dataset_options(mt::tiny_config(), "val", false);
    opt.input_scale = scale;
    opt.image_size = {0, 0};  // the config's 1,024 points fit in 40x32 = 1,280 pixels too
    const data::YcbVideoDataset ds(opt);
    Generator g1(42), g2(42);
    const data::Sample want = ds.load(id, g1, false);
    const data::Sample got = preprocess_rgbd(im, meta.K, meta.factor_depth, opt, g2);
    SCOPED_TRACE("scale " + std::to_string(scale));
    expect_same_sample(got, want);
    // No ground truth: all background, instance slots empty but present (they batch like dataset samples).
    for (int64_t l : got.labels) EXPECT_EQ(l, 0);
    EXPECT_EQ(got.targets.num_instances, 0);
    EXPECT_EQ(got.targets.cls_ids.size(), static_cast<size_t>(opt.max_instances));
  }
}

TEST(FramePreprocess, IntrinsicsAndScaleParsing) {
  const Eigen::Matrix3d K = parse_intrinsics("1066.778, 1067.487,312.9869,241.3109");
  EXPECT_DOUBLE_EQ(K(0, 0), 1066.778);
  EXPECT_DOUBLE_EQ(K(1, 1), 1067.487);
  EXPECT_DOUBLE_EQ(K(0, 2), 312.9869);
  EXPECT_DOUBLE_EQ(K(1, 2), 241.3109);
  EXPECT_DOUBLE_EQ(K(2, 2), 1.0);
  for (const char* bad : {"1,2,3", "1,2,3,4,5", "a,2,3,4", "0,1,2,3", "1,2,3,4x"})
    EXPECT_NE(kg::test::error_message([&] { parse_intrinsics(bad); }).find("--intrinsics"), std::string::npos) << bad;

  EXPECT_DOUBLE_EQ(fit_input_scale(640, 480, 160, 120, 0.25, "c.png"), 0.25);
  EXPECT_DOUBLE_EQ(fit_input_scale(320, 240, 160, 120, 0.25, "c.png"), 0.5);  // same aspect, other size
  EXPECT_DOUBLE_EQ(fit_input_scale(160, 120, 160, 120, 0.25, "c.png"), 1.0);
  const std::string msg = kg::test::error_message([] { fit_input_scale(640, 360, 160, 120, 0.25, "cam.png"); });
  EXPECT_NE(msg.find("cam.png"), std::string::npos) << msg;
  EXPECT_NE(msg.find("640x360"), std::string::npos) << msg;
  EXPECT_NE(msg.find("640x480"), std::string::npos) << msg;
  EXPECT_NE(kg::test::error_message([] { fit_input_scale(80, 60, 160, 120, 1.0, "small.png"); }).find("small.png"),
            std::string::npos);
}

TEST(DetectionSelect, EqualsPredict) {
  const mt::TinyModel& m = mt::tiny_model();
  const data::YcbVideoDataset ds(train::dataset_options(m.cfg, "val", false));
  std::vector<data::Sample> s;
  s.push_back(ds.get(0));
  s.push_back(ds.get(1));
  train::BatchTensors bt = train::batch_to_tensors(data::collate(std::move(s)));
  const auto want = m.net->predict(bt.inputs);
  bt.inputs.labels = Tensor();
  nn::kgpose::KGposeOutputs out;
  {
    NoGradGuard ng;
    out = m.net->forward(bt.inputs);
  }
  const auto got = select_detections(out);
  ASSERT_EQ(got.size(), want.size());
  for (size_t b = 0; b < got.size(); ++b) {
    ASSERT_EQ(got[b].size(), want[b].size()) << b;
    for (size_t k = 0; k < got[b].size(); ++k) {
      EXPECT_EQ(got[b][k].cls, want[b][k].cls);
      EXPECT_EQ(got[b][k].num_points, want[b][k].num_points);
      EXPECT_DOUBLE_EQ(got[b][k].score, want[b][k].score);
      for (size_t i = 0; i < 9; ++i) EXPECT_DOUBLE_EQ(got[b][k].R[i], want[b][k].R[i]);
      for (size_t i = 0; i < 3; ++i) EXPECT_DOUBLE_EQ(got[b][k].t[i], want[b][k].t[i]);
    }
  }
  // min_points above N removes every detection.
  nn::kgpose::PredictOptions strict;
  strict.min_points = m.cfg.data.n_points + 1;
  for (const auto& d : select_detections(out, strict)) EXPECT_TRUE(d.empty());
}

class InferMain : public ::testing::Test {
 protected:
  const mt::TinyModel& m = mt::tiny_model();
  kg::test::TempDir dir{"infer_main"};
  data::FramePaths paths = data::frame_paths(mt::synth_root(), first_val_frame());
  std::string base() const {
    return "--checkpoint " + mt::quoted(m.checkpoint) + " --color " + mt::quoted(paths.color) + " --depth " +
           mt::quoted(paths.depth);
  }
};

TEST_F(InferMain, WritesJsonAndOverlay) {
  const fs::path out = dir.path / "out";
  const mt::ProgramResult r = mt::run_program("kgpose_infer", base() + " --meta " + mt::quoted(paths.meta) +
                                                                     " --out " + mt::quoted(out));
  ASSERT_EQ(r.rc, 0) << r.output;
  const auto j = nlohmann::json::parse(read_text_file(out / "poses.json"));
  EXPECT_EQ(j["depth_scale"].get<double>(), 10000.0);  // the synthetic meta's factor_depth
  EXPECT_EQ(j["image"]["width"].get<int>(), 80);
  ASSERT_TRUE(j["detections"].is_array());
  for (const auto& d : j["detections"]) {
    EXPECT_GE(d["class_id"].get<int>(), 1);
    EXPECT_FALSE(d["name"].get<std::string>().empty());
    Eigen::Matrix3d R;
    for (int a = 0; a < 3; ++a)
      for (int b = 0; b < 3; ++b) R(a, b) = d["R"][a][b].get<double>();
    EXPECT_LT((R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff(), 1e-5);
    EXPECT_EQ(d["t"].size(), 3u);
    EXPECT_GT(d["num_points"].get<int64_t>(), 0);
  }
  for (const char* k : {"read", "load_model", "preprocess", "network", "selection", "total"})
    EXPECT_GE(j["times_s"][k].get<double>(), 0.0) << k;
  EXPECT_GT(j["times_s"]["network"].get<double>(), 0.0);
  const cv::Mat overlay = data::read_color_png(out / "overlay.png");
  const cv::Mat color = data::read_color_png(paths.color);
  EXPECT_EQ(overlay.size(), color.size());
  EXPECT_NE(r.output.find("network"), std::string::npos) << r.output;

  // The same frame with --intrinsics (the meta's K) and no --out: JSON on stdout, same detections.
  const data::YcbMeta meta = data::read_ycb_meta(paths.meta);
  const std::string intr = std::to_string(meta.K(0, 0)) + "," + std::to_string(meta.K(1, 1)) + "," +
                           std::to_string(meta.K(0, 2)) + "," + std::to_string(meta.K(1, 2));
  const mt::ProgramResult s = mt::run_program("kgpose_infer", base() + " --intrinsics " + intr);
  ASSERT_EQ(s.rc, 0) << s.output;
  // stdout's JSON object, without the stderr lines around it (they hold no braces).
  const size_t open = s.output.find('{'), close = s.output.rfind('}');
  ASSERT_TRUE(open != std::string::npos && close != std::string::npos && open < close) << s.output;
  const auto k = nlohmann::json::parse(s.output.substr(open, close - open + 1));
  ASSERT_EQ(k["detections"].size(), j["detections"].size());
  for (size_t i = 0; i < k["detections"].size(); ++i)
    EXPECT_EQ(k["detections"][i]["class_id"], j["detections"][i]["class_id"]);
}

TEST_F(InferMain, BadInputsNameTheFile) {
  // Missing checkpoint.
  const fs::path nock = dir.path / "missing_ck";
  mt::ProgramResult r = mt::run_program(
      "kgpose_infer", "--checkpoint " + mt::quoted(nock) + " --color " + mt::quoted(paths.color) + " --depth " +
                          mt::quoted(paths.depth) + " --intrinsics 100,100,40,32");
  EXPECT_EQ(r.rc, 1);
  EXPECT_NE(r.output.find(nock.string()), std::string::npos) << r.output;

  // Depth PNG that is 8-bit, not uint16.
  const fs::path d8 = dir.path / "depth8.png";
  data::write_color_png(d8, cv::Mat(64, 80, CV_8UC3, cv::Scalar(1, 2, 3)));
  r = mt::run_program("kgpose_infer", "--checkpoint " + mt::quoted(m.checkpoint) + " --color " +
                                            mt::quoted(paths.color) + " --depth " + mt::quoted(d8) +
                                            " --intrinsics 100,100,40,32");
  EXPECT_EQ(r.rc, 1);
  EXPECT_NE(r.output.find(d8.string()), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("16"), std::string::npos) << r.output;

  // Depth of another size than the colour image.
  const fs::path dsmall = dir.path / "depth_small.png";
  data::write_depth_png(dsmall, cv::Mat(32, 40, CV_16UC1, cv::Scalar(5000)));
  r = mt::run_program("kgpose_infer", "--checkpoint " + mt::quoted(m.checkpoint) + " --color " +
                                            mt::quoted(paths.color) + " --depth " + mt::quoted(dsmall) +
                                            " --intrinsics 100,100,40,32");
  EXPECT_EQ(r.rc, 1);
  EXPECT_NE(r.output.find(dsmall.string()), std::string::npos) << r.output;

  // Missing colour file.
  const fs::path nocolor = dir.path / "no_color.png";
  r = mt::run_program("kgpose_infer", "--checkpoint " + mt::quoted(m.checkpoint) + " --color " +
                                            mt::quoted(nocolor) + " --depth " + mt::quoted(paths.depth) +
                                            " --intrinsics 100,100,40,32");
  EXPECT_EQ(r.rc, 1);
  EXPECT_NE(r.output.find(nocolor.string()), std::string::npos) << r.output;

  // An all-zero depth map, a colour image of the wrong aspect ratio, and no intrinsics.
  const fs::path dzero = dir.path / "depth_zero.png";
  data::write_depth_png(dzero, cv::Mat::zeros(64, 80, CV_16UC1));
  r = mt::run_program("kgpose_infer", "--checkpoint " + mt::quoted(m.checkpoint) + " --color " +
                                            mt::quoted(paths.color) + " --depth " + mt::quoted(dzero) +
                                            " --intrinsics 100,100,40,32");
  EXPECT_EQ(r.rc, 1);
  EXPECT_NE(r.output.find(dzero.string()), std::string::npos) << r.output;
  const fs::path wide = dir.path / "wide.png", wide_d = dir.path / "wide_d.png";
  data::write_color_png(wide, cv::Mat(64, 120, CV_8UC3, cv::Scalar(9, 9, 9)));
  data::write_depth_png(wide_d, cv::Mat(64, 120, CV_16UC1, cv::Scalar(8000)));
  r = mt::run_program("kgpose_infer", "--checkpoint " + mt::quoted(m.checkpoint) + " --color " +
                                            mt::quoted(wide) + " --depth " + mt::quoted(wide_d) +
                                            " --intrinsics 100,100,60,32");
  EXPECT_EQ(r.rc, 1);
  EXPECT_NE(r.output.find(wide.string()), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("80x64"), std::string::npos) << r.output;
  r = mt::run_program("kgpose_infer", base());
  EXPECT_EQ(r.rc, 1);
  EXPECT_NE(r.output.find("--intrinsics"), std::string::npos) << r.output;
}
