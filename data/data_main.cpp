// kgpose_data: dataset inspection (`inspect ROOT FRAME`): objects, poses, K, depth and point counts, and a
// PNG with the projected model points and keypoints so users can check their data and units. ROOT is a
// YCB-Video root, or a BOP root (one with models/models_info.json), whose frames are SPLIT/SCENE/IMAGE.
#include <cstdio>
#include <iostream>
#include <set>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>

#include "core/check.h"
#include "data/image_io.h"
#include "data/pointcloud.h"
#include "data/ycb_classes.h"
#include "data/ycb_video.h"

namespace {

using namespace kg::data;

cv::Scalar class_colour(int cls) {
  // Distinct, bright colours (golden-ratio hue steps), RGB order.
  cv::Mat hsv(1, 1, CV_8UC3, cv::Scalar((cls * 47) % 180, 220, 255)), rgb;
  cv::cvtColor(hsv, rgb, cv::COLOR_HSV2RGB);
  const cv::Vec3b c = rgb.at<cv::Vec3b>(0, 0);
  return cv::Scalar(c[0], c[1], c[2]);
}

// A BOP frame "test/000048/000001" (split folder, scene id, image id).
FrameId parse_bop_frame(const std::string& text, std::string& split) {
  const size_t a = text.find('/'), b = text.find('/', a == std::string::npos ? a : a + 1);
  auto number = [&](const std::string& s) {
    KG_CHECK(!s.empty() && s.size() <= 9 && s.find_first_not_of("0123456789") == std::string::npos, "frame '",
             text.substr(0, 80), "': expected SPLIT/SCENE/IMAGE of a BOP root, e.g. test/000048/000001");
    return std::stoi(s);
  };
  KG_CHECK(a != std::string::npos && b != std::string::npos && a > 0, "frame '", text.substr(0, 80),
           "': expected SPLIT/SCENE/IMAGE of a BOP root, e.g. test/000048/000001");
  split = text.substr(0, a);
  return FrameId{number(text.substr(a + 1, b - a - 1)), number(text.substr(b + 1))};
}

int inspect(const std::string& root, const std::string& frame, bool json, const std::string& png,
            const std::string& kp_dir, int64_t n_points) {
  DatasetOptions opt;
  opt.root = root;
  opt.bop = std::filesystem::exists(std::filesystem::path(root) / "models" / "models_info.json");
  const FrameId id = opt.bop ? parse_bop_frame(frame, opt.split) : parse_frame_id(frame);
  opt.frames = {id};
  opt.keypoint_dir = kp_dir;
  opt.num_points = n_points;
  opt.build_tables = false;
  opt.image_size = {0, 0};
  opt.check_model_units = false;  // reported below as a warning (the projection leaves the mask)
  YcbVideoDataset ds(opt);
  const RawFrame raw = ds.read_raw(id, {0, 0});
  const std::string frame_name = opt.bop ? frame : id.rel();
  kg::Generator gen(0);
  const Sample s = ds.load(id, gen, false);
  const std::set<int64_t> distinct(s.choose.begin(), s.choose.end());

  nlohmann::json j;
  j["frame"] = frame_name;
  j["layout"] = opt.bop ? "bop" : "ycb";
  j["width"] = raw.rgb.cols;
  j["height"] = raw.rgb.rows;
  j["factor_depth"] = raw.meta.factor_depth;
  j["intrinsic_from_file"] = raw.meta.has_intrinsic;
  for (int r = 0; r < 3; ++r) j["K"].push_back({raw.meta.K(r, 0), raw.meta.K(r, 1), raw.meta.K(r, 2)});
  const double median_depth = median_valid_depth(depth_to_metres(raw.depth, raw.meta.factor_depth));
  j["valid_depth_pixels"] = s.valid_depth_pixels;
  j["median_depth_m"] = median_depth;
  j["filled_depth_pixels"] = s.filled_depth_pixels;
  j["sampled_points"] = s.num_points;
  j["distinct_sampled_pixels"] = distinct.size();
  j["objects"] = nlohmann::json::array();
  j["warnings"] = nlohmann::json::array();
  if (!opt.bop && raw.meta.factor_depth != 10000.0)
    j["warnings"].push_back("factor_depth is " + std::to_string(raw.meta.factor_depth) +
                            ", YCB-Video uses 10000");
  if (const std::string w = depth_scale_warning(median_depth, raw.meta.factor_depth); !w.empty())
    j["warnings"].push_back(w);

  cv::Mat canvas = raw.rgb.clone();
  const Eigen::Matrix3d& K = raw.meta.K;
  for (size_t i = 0; i < raw.meta.cls_indexes.size(); ++i) {
    const int cls = raw.meta.cls_indexes[i];
    const Pose34& P = raw.meta.poses[i];
    const Eigen::Matrix3d R = P.leftCols<3>();
    const Eigen::Vector3d t = P.col(3);
    nlohmann::json o;
    o["cls"] = cls;
    o["name"] = std::string(ycb_class_name(cls));
    for (int r = 0; r < 3; ++r) o["R"].push_back({R(r, 0), R(r, 1), R(r, 2)});
    o["t"] = {t[0], t[1], t[2]};
    o["label_pixels"] = cv::countNonZero(raw.label == cls);
    o["sampled_points"] = std::count(s.labels.begin(), s.labels.end(), cls);
    const ObjectModel& m = ds.model(cls);
    const cv::Scalar col = class_colour(cls);
    int64_t in_img = 0, in_mask = 0;
    auto project = [&](const Eigen::Vector3d& x, cv::Point& px) {
      const Eigen::Vector3d c = R * x + t;
      if (c.z() <= 1e-6) return false;
      const Eigen::Vector3d q = K * c;
      px = cv::Point(static_cast<int>(std::lround(q.x() / q.z())),
                     static_cast<int>(std::lround(q.y() / q.z())));
      return px.x >= 0 && px.y >= 0 && px.x < canvas.cols && px.y < canvas.rows;
    };
    for (Eigen::Index k = 0; k < m.points.rows(); ++k) {
      cv::Point px;
      if (!project(m.points.row(k).transpose(), px)) continue;
      ++in_img;
      in_mask += raw.label.at<uint8_t>(px) == cls;
      cv::circle(canvas, px, canvas.cols >= 320 ? 1 : 0, col, cv::FILLED);
    }
    o["model_points_in_image"] = in_img;
    o["model_points_on_label"] = in_mask;
    // The usual unit mistakes (mm models, mm translations) throw the projection far off the mask.
    if (in_img < m.points.rows() / 10)
      j["warnings"].push_back(o["name"].get<std::string>() + ": only " + std::to_string(in_img) + " of " +
                              std::to_string(m.points.rows()) +
                              " model points project into the image (units or pose?)");
    else if (in_mask < in_img / 2)
      j["warnings"].push_back(o["name"].get<std::string>() + ": only " + std::to_string(in_mask) + " of " +
                              std::to_string(in_img) +
                              " projected model points fall on its label (units or pose?)");
    for (int k = 0; k < 8; ++k) {
      cv::Point px;
      if (project(m.keypoints.row(k).transpose(), px))
        cv::circle(canvas, px, 4, cv::Scalar(255, 255, 255), 2);
    }
    cv::Point pc;
    if (project(m.center, pc)) cv::drawMarker(canvas, pc, col, cv::MARKER_CROSS, 12, 2);
    j["objects"].push_back(o);
  }
  if (!png.empty()) write_color_png(png, canvas);

  if (json) {
    std::cout << j.dump(2) << "\n";
    return 0;
  }
  std::printf("frame %s  %dx%d  factor_depth %g  K %s\n", frame_name.c_str(), raw.rgb.cols, raw.rgb.rows,
              raw.meta.factor_depth,
              opt.bop                  ? "(scene_camera.json)"
              : raw.meta.has_intrinsic ? "(intrinsic_matrix)"
                                       : "(K1/K2 rule)");
  for (int r = 0; r < 3; ++r) std::printf("  [%10.4f %10.4f %10.4f]\n", K(r, 0), K(r, 1), K(r, 2));
  std::printf(
      "valid depth pixels %lld (after filling %lld), median depth %.3f m, sampled points %lld (%zu distinct "
      "pixels)\n",
      static_cast<long long>(s.valid_depth_pixels), static_cast<long long>(s.filled_depth_pixels),
      median_depth, static_cast<long long>(s.num_points), distinct.size());
  for (const auto& o : j["objects"]) {
    std::printf("object %2d %-22s label px %6d  points %6lld  model pts on label %lld/%lld\n",
                o["cls"].get<int>(), o["name"].get<std::string>().c_str(), o["label_pixels"].get<int>(),
                static_cast<long long>(o["sampled_points"].get<int64_t>()),
                static_cast<long long>(o["model_points_on_label"].get<int64_t>()),
                static_cast<long long>(o["model_points_in_image"].get<int64_t>()));
    for (int r = 0; r < 3; ++r)
      std::printf("    R [%8.5f %8.5f %8.5f]%s\n", o["R"][r][0].get<double>(), o["R"][r][1].get<double>(),
                  o["R"][r][2].get<double>(),
                  r == 0 ? ("  t [" + std::to_string(o["t"][0].get<double>()) + " " +
                            std::to_string(o["t"][1].get<double>()) + " " +
                            std::to_string(o["t"][2].get<double>()) + "] m")
                               .c_str()
                         : "");
  }
  for (const auto& w : j["warnings"]) std::printf("WARNING: %s\n", w.get<std::string>().c_str());
  if (!png.empty()) std::printf("wrote %s\n", png.c_str());
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"kgpose_data: YCB-Video and BOP dataset tools"};
  app.require_subcommand(1);
  auto* ins = app.add_subcommand("inspect", "print a frame's objects, poses, K and point counts");
  std::string root, frame, png, kp_dir;
  bool json = false;
  int64_t n_points = 12800;
  ins->add_option("ROOT", root, "dataset root (YCB-Video layout, or BOP: with models/models_info.json)")
      ->required();
  ins->add_option("FRAME", frame,
                  "frame id: 0048/000001, data/0048/000001 or data_syn/000001; on a BOP root "
                  "SPLIT/SCENE/IMAGE, e.g. test/000048/000001")
      ->required();
  ins->add_flag("--json", json, "print the facts as JSON");
  ins->add_option("--png", png,
                  "write an overlay PNG of projected model points (dots) and keypoints (circles)");
  ins->add_option("--keypoints", kp_dir, "keypoint folder (default ROOT/keypoints)");
  ins->add_option("--points", n_points, "points to sample (default 12800)");
  CLI11_PARSE(app, argc, argv);
  try {
    return inspect(root, frame, json, png, kp_dir, n_points);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "kgpose_data: %s\n", e.what());
    return 1;
  }
}
