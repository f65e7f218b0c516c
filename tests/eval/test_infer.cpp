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
#include "eval/frame_preprocess.h"
#include "eval/infer_runner.h"
#include "eval/overlay.h"
#include "model/batch_tensors.h"
#include "model_fixture.h"
#include "nn/kgpose/kgpose_net.h"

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
  for (size_t j = 0; j < 3; ++j)
    EXPECT_EQ(a.tables.r2p_up_nei_idx[j].idx, b.tables.r2p_up_nei_idx[j].idx) << j;
}

}  // namespace

TEST(FramePreprocess, MatchesTheDatasetAtFullAndHalfScale) {
  const data::FrameId id = first_val_frame();
  const data::FramePaths paths = data::frame_paths(mt::synth_root(), id);
  const RgbdImages im = read_rgbd_images(paths.color, paths.depth);
  const data::YcbMeta meta = data::read_ycb_meta(paths.meta);
  for (double scale : {1.0, 0.5}) {
    data::DatasetOptions opt = model::dataset_options(mt::tiny_config(), "val", false);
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
    EXPECT_NE(kg::test::error_message([&] { parse_intrinsics(bad); }).find("--intrinsics"), std::string::npos)
        << bad;

  EXPECT_DOUBLE_EQ(fit_input_scale(640, 480, 160, 120, 0.25, "c.png"), 0.25);
  EXPECT_DOUBLE_EQ(fit_input_scale(320, 240, 160, 120, 0.25, "c.png"), 0.5);  // same aspect, other size
  EXPECT_DOUBLE_EQ(fit_input_scale(160, 120, 160, 120, 0.25, "c.png"), 1.0);
  const std::string msg =
      kg::test::error_message([] { fit_input_scale(640, 360, 160, 120, 0.25, "cam.png"); });
  EXPECT_NE(msg.find("cam.png"), std::string::npos) << msg;
  EXPECT_NE(msg.find("640x360"), std::string::npos) << msg;
  EXPECT_NE(msg.find("640x480"), std::string::npos) << msg;
  EXPECT_NE(
      kg::test::error_message([] { fit_input_scale(80, 60, 160, 120, 1.0, "small.png"); }).find("small.png"),
      std::string::npos);
}

TEST(FramePreprocess, CentreCropToTheModelsAspectRatio) {
  auto expect_rect = [](const CropRect& r, int x, int y, int w, int h) {
    EXPECT_EQ(r.x, x);
    EXPECT_EQ(r.y, y);
    EXPECT_EQ(r.width, w);
    EXPECT_EQ(r.height, h);
  };
  expect_rect(centre_crop_to_aspect(1280, 720, 640, 480), 160, 0, 960, 720);  // 16:9 RealSense colour
  expect_rect(centre_crop_to_aspect(848, 480, 640, 480), 104, 0, 640, 480);
  expect_rect(centre_crop_to_aspect(640, 480, 640, 480), 0, 0, 640, 480);  // already 4:3: whole image
  expect_rect(centre_crop_to_aspect(1280, 960, 640, 480), 0, 0, 1280, 960);
  expect_rect(centre_crop_to_aspect(480, 640, 640, 480), 0, 140, 480, 360);  // portrait: rows cut
  expect_rect(centre_crop_to_aspect(641, 480, 640, 480), 0, 0, 640, 480);    // one column too many: cut
  // The crop then fits the model's input exactly.
  const CropRect r = centre_crop_to_aspect(1920, 1080, 640, 480);
  EXPECT_NO_THROW(fit_input_scale(r.width, r.height, 640, 480, 1.0, "frame"));
  const Eigen::Matrix3d K = parse_intrinsics("600,601,650.5,361.25");
  const Eigen::Matrix3d Kc = crop_intrinsics(K, centre_crop_to_aspect(1280, 720, 640, 480));
  EXPECT_DOUBLE_EQ(Kc(0, 2), 490.5);
  EXPECT_DOUBLE_EQ(Kc(1, 2), 361.25);
  EXPECT_DOUBLE_EQ(Kc(0, 0), 600.0);
  EXPECT_DOUBLE_EQ(Kc(1, 1), 601.0);
  RgbdImages im;
  im.rgb = cv::Mat(64, 120, CV_8UC3, cv::Scalar(1, 2, 3));
  im.depth = cv::Mat(64, 120, CV_16UC1, cv::Scalar(7));
  im.color_path = "frame.png";
  try {
    crop_images(im, CropRect{50, 0, 80, 64});
    ADD_FAILURE() << "a crop past the right edge must throw";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("frame.png"), std::string::npos) << e.what();
  }
}

TEST(DetectionSelect, EqualsPredict) {
  const mt::TinyModel& m = mt::tiny_model();
  const data::YcbVideoDataset ds(model::dataset_options(m.cfg, "val", false));
  std::vector<data::Sample> s;
  s.push_back(ds.get(0));
  s.push_back(ds.get(1));
  model::BatchTensors bt = model::batch_to_tensors(data::collate(std::move(s)));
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
  const mt::ProgramResult r = mt::run_program(
      "kgpose_infer", base() + " --meta " + mt::quoted(paths.meta) + " --out " + mt::quoted(out));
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
  // Upscaled by an integer factor to at least 640 pixels wide (the frame is 80 wide).
  EXPECT_EQ(overlay.cols, color.cols * upscale_factor(color.cols, 640));
  EXPECT_EQ(overlay.rows, color.rows * upscale_factor(color.cols, 640));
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

// --set eval.icp_iterations: the same detections, refined (and said so in the JSON, with the stage's time); a
// dataset root without models/ is named.
TEST_F(InferMain, IcpRefinementIsSwitchedOnByTheConfigKey) {
  const std::string meta = " --meta " + mt::quoted(paths.meta);
  const mt::ProgramResult plain = mt::run_program("kgpose_infer", base() + meta);
  const mt::ProgramResult icp =
      mt::run_program("kgpose_infer", base() + meta + " --set eval.icp_iterations=20");
  ASSERT_EQ(plain.rc, 0) << plain.output;
  ASSERT_EQ(icp.rc, 0) << icp.output;
  auto json_of = [](const std::string& out) {
    const size_t open = out.find('{'), close = out.rfind('}');
    return nlohmann::json::parse(out.substr(open, close - open + 1));
  };
  const auto a = json_of(plain.output), b = json_of(icp.output);
  EXPECT_NE(a["refinement"].get<std::string>().find("none"), std::string::npos);
  EXPECT_NE(b["refinement"].get<std::string>().find("20 iterations"), std::string::npos);
  EXPECT_GE(b["times_s"]["refine"].get<double>(), 0.0);
  ASSERT_EQ(a["detections"].size(), b["detections"].size());
  for (size_t i = 0; i < a["detections"].size(); ++i)
    EXPECT_EQ(a["detections"][i]["class_id"], b["detections"][i]["class_id"]);
  EXPECT_GE(b["unrefined_detections"].get<int64_t>(), 0);
  // A root without any model points is named (--models must hold models/).
  fs::create_directories(dir.path / "empty" / "models");
  const mt::ProgramResult no_models =
      mt::run_program("kgpose_infer", base() + meta + " --set eval.icp_iterations=20 --models " +
                                          mt::quoted(dir.path / "empty"));
  EXPECT_NE(no_models.rc, 0);
  EXPECT_NE(no_models.output.find("points.xyz"), std::string::npos) << no_models.output;
}

// A frame of another aspect ratio: the model's 80x64 frame inside a 120x64 canvas of other content, with the
// principal point 20 pixels further right. --crop center cuts exactly the frame back out, so the poses are
// the same to the last bit as the frame's own; without --crop the error points to it.
TEST_F(InferMain, CropCenterFindsTheSamePosesInAWiderFrame) {
  const cv::Mat color = data::read_color_png(paths.color);
  const cv::Mat depth = data::read_depth_png(paths.depth, {color.cols, color.rows});
  ASSERT_EQ(color.cols, 80);
  cv::Mat wide_c(color.rows, color.cols + 40, CV_8UC3, cv::Scalar(200, 30, 90));
  cv::Mat wide_d(color.rows, color.cols + 40, CV_16UC1, cv::Scalar(3000));
  color.copyTo(wide_c(cv::Rect(20, 0, color.cols, color.rows)));
  depth.copyTo(wide_d(cv::Rect(20, 0, color.cols, color.rows)));
  const fs::path wc = dir.path / "wide_color.png", wd = dir.path / "wide_depth.png";
  data::write_color_png(wc, wide_c);
  data::write_depth_png(wd, wide_d);
  auto detections = [](const mt::ProgramResult& r) {
    const size_t open = r.output.find('{'), close = r.output.rfind('}');
    EXPECT_TRUE(open != std::string::npos && close != std::string::npos && open < close) << r.output;
    return nlohmann::json::parse(r.output.substr(open, close - open + 1));
  };
  const mt::ProgramResult own = mt::run_program("kgpose_infer", base() + " --intrinsics 100,100,40,32");
  ASSERT_EQ(own.rc, 0) << own.output;
  const std::string wide_args = "--checkpoint " + mt::quoted(m.checkpoint) + " --color " + mt::quoted(wc) +
                                " --depth " + mt::quoted(wd) + " --intrinsics 100,100,60,32";
  const mt::ProgramResult cut = mt::run_program("kgpose_infer", wide_args + " --crop center");
  ASSERT_EQ(cut.rc, 0) << cut.output;
  const auto a = detections(own), b = detections(cut);
  EXPECT_EQ(b["crop"]["x"].get<int>(), 20);
  EXPECT_EQ(b["crop"]["width"].get<int>(), 80);
  EXPECT_EQ(b["crop"]["height"].get<int>(), 64);
  EXPECT_EQ(b["image"]["width"].get<int>(), 120);
  EXPECT_EQ(b["intrinsics"]["cx"].get<double>(), 60.0);  // the full frame's
  EXPECT_EQ(a["crop"]["width"].get<int>(), 80);
  ASSERT_FALSE(a["detections"].empty());  // the untrained tiny model labels some points as objects
  EXPECT_EQ(b["detections"], a["detections"]);
  const mt::ProgramResult uncut = mt::run_program("kgpose_infer", wide_args);
  EXPECT_EQ(uncut.rc, 1);
  EXPECT_NE(uncut.output.find("--crop center"), std::string::npos) << uncut.output;
}

// A depth scale 10x off: too small a scale (a YCB-Video PNG read as millimetres) puts the scene beyond hole
// filling's 3 m, and the error says what the median depth was and which scales are usual; too large a scale
// (millimetres read as YCB's 10000) still runs, with a warning in the JSON and on stderr. The right scale
// warns not.
TEST_F(InferMain, DepthScaleMistakesAreNamed) {
  const std::string args = base() + " --intrinsics 100,100,40,32";
  const auto json_of = [](const mt::ProgramResult& r) {
    const size_t open = r.output.find('{'), close = r.output.rfind('}');
    EXPECT_TRUE(open != std::string::npos && close != std::string::npos && open < close) << r.output;
    return nlohmann::json::parse(r.output.substr(open, close - open + 1));
  };
  const mt::ProgramResult ok = mt::run_program("kgpose_infer", args);
  ASSERT_EQ(ok.rc, 0) << ok.output;
  const auto j = json_of(ok);
  const double median = j["median_depth_m"].get<double>();
  EXPECT_GT(median, 0.2);
  EXPECT_LT(median, 3.0);
  EXPECT_FALSE(j.contains("warning"));
  EXPECT_EQ(ok.output.find("warning"), std::string::npos) << ok.output;

  const mt::ProgramResult big = mt::run_program("kgpose_infer", args + " --depth-scale 100000");
  ASSERT_EQ(big.rc, 0) << big.output;
  const auto b = json_of(big);
  EXPECT_NEAR(b["median_depth_m"].get<double>(), median / 10, 1e-6);
  ASSERT_TRUE(b.contains("warning"));
  EXPECT_NE(b["warning"].get<std::string>().find("depth scale is wrong"), std::string::npos);
  EXPECT_NE(big.output.find("kgpose_infer: warning: the median depth is"), std::string::npos) << big.output;

  const mt::ProgramResult small = mt::run_program("kgpose_infer", args + " --depth-scale 1000");
  EXPECT_EQ(small.rc, 1);
  EXPECT_NE(small.output.find(paths.depth.string()), std::string::npos) << small.output;
  EXPECT_NE(small.output.find("after hole filling"), std::string::npos) << small.output;
  EXPECT_NE(small.output.find("median depth"), std::string::npos) << small.output;
  EXPECT_NE(small.output.find("depth scale is wrong"), std::string::npos) << small.output;
}

TEST_F(InferMain, BadInputsNameTheFile) {
  // Missing checkpoint.
  const fs::path nock = dir.path / "missing_ck";
  mt::ProgramResult r = mt::run_program(
      "kgpose_infer", "--checkpoint " + mt::quoted(nock) + " --color " + mt::quoted(paths.color) +
                          " --depth " + mt::quoted(paths.depth) + " --intrinsics 100,100,40,32");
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
