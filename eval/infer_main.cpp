// kgpose_infer: runs a trained checkpoint on one RGB-D frame of the user's own camera (no ground truth) and
// reports the 6D pose of every detected object as JSON, an overlay PNG and the time of each stage.
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <set>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "core/atomic_file.h"
#include "core/check.h"
#include "core/parallel.h"
#include "core/thread_limit.h"
#include "data/image_io.h"
#include "data/ycb_meta.h"
#include "eval/dataset_gt.h"
#include "eval/infer_runner.h"
#include "eval/model_predict.h"
#include "model/net_factory.h"

namespace fs = std::filesystem;
using namespace kg;
using namespace kg::eval;

namespace {

struct Args {
  std::string checkpoint, color, depth, intrinsics, meta, out, models, crop = "none";
  std::vector<std::string> overrides;
  double depth_scale = 10000.0;
  bool depth_scale_given = false;
  int64_t min_points = 1;
  int64_t seed = 0;
  int threads = 0;
};

void say(const std::string& msg) { std::cerr << "kgpose_infer: " << msg << "\n"; }

double since(std::chrono::steady_clock::time_point& t0) {
  const auto now = std::chrono::steady_clock::now();
  const double s = std::chrono::duration<double>(now - t0).count();
  t0 = now;
  return s;
}

// Model points for the overlay: ROOT/models/<class>/points.xyz of the detected classes, where present.
ModelSet overlay_models(const std::string& root, const std::vector<nn::kgpose::DetectedPose>& det) {
  ModelSet set;
  if (root.empty()) return set;
  data::ModelPaths paths;
  paths.root = root;
  for (const auto& d : det) {
    const int c = static_cast<int>(d.cls);
    if (c < 1 || c > 21 || set.count(c) > 0 || !fs::exists(paths.points(c))) continue;
    const fs::path file = paths.points(c);
    set.emplace(c, ModelPoints(data::read_xyz_file(file), file.string()));
  }
  return set;
}

int run(const Args& a) {
  KG_CHECK(a.intrinsics.empty() != a.meta.empty(),
           "give exactly one of --intrinsics fx,fy,cx,cy or --meta FILE-meta.mat (the colour camera's "
           "intrinsics)");
  check_thread_count(a.threads, "--threads");
  KG_CHECK(a.min_points >= 1, "--min-points must be >= 1 (the points a class needs to be reported), got ",
           a.min_points);
  KG_CHECK(a.seed >= 0, "--seed must be >= 0, got ", a.seed);
  KG_CHECK(a.models.empty() || fs::is_directory(fs::path(a.models) / "models"), "--models ", a.models,
           ": no folder ", (fs::path(a.models) / "models").string(),
           " (expected a dataset root with models/<class>/points.xyz)");
  if (a.threads > 0) set_num_threads(a.threads);
  auto total0 = std::chrono::steady_clock::now();
  auto t0 = total0;
  nlohmann::ordered_json times;

  Eigen::Matrix3d K;
  double depth_scale = a.depth_scale;
  if (!a.meta.empty()) {
    const data::YcbMeta meta = data::read_ycb_meta(a.meta);
    K = meta.K;
    if (!a.depth_scale_given) depth_scale = meta.factor_depth;
  } else {
    K = parse_intrinsics(a.intrinsics);
  }
  KG_CHECK(depth_scale > 0, "--depth-scale must be > 0 (raw depth units per metre; YCB-Video: 10000), got ",
           depth_scale);
  // The user's files first: a wrong path or type fails before the (slow) model load.
  const RgbdImages images = read_rgbd_images(a.color, a.depth);
  // A principal point outside the image is a typo or intrinsics of another camera / resolution.
  KG_CHECK(K(0, 2) >= 0 && K(0, 2) <= images.rgb.cols && K(1, 2) >= 0 && K(1, 2) <= images.rgb.rows,
           "principal point (cx, cy) = (", K(0, 2), ", ", K(1, 2), ") of ",
           a.meta.empty() ? "--intrinsics" : a.meta, " lies outside the ", images.rgb.cols, "x",
           images.rgb.rows, " colour image ", a.color,
           " (expected 0 <= cx <= width, 0 <= cy <= height, in pixels of the given images)");
  times["read"] = since(t0);
  const model::LoadedModel m = model::load_model(a.checkpoint, a.overrides);
  times["load_model"] = since(t0);

  // --crop center: the network sees the centred part of the frame with its aspect ratio, with the principal
  // point moved alike; the camera is the same, so the poses (and the overlay on the full frame) need no
  // change.
  CropRect crop{0, 0, images.rgb.cols, images.rgb.rows};
  if (a.crop == "center")
    crop = centre_crop_to_aspect(images.rgb.cols, images.rgb.rows, m.config.data.image_width,
                                 m.config.data.image_height);
  const bool cropped = crop.width != images.rgb.cols || crop.height != images.rgb.rows;
  const RgbdImages net_images = cropped ? crop_images(images, crop) : images;
  const Eigen::Matrix3d net_K = crop_intrinsics(K, crop);
  const data::DatasetOptions opt =
      infer_dataset_options(m.config, net_images.rgb.cols, net_images.rgb.rows, a.color);
  nn::kgpose::PredictOptions popt;
  popt.min_points = a.min_points;
  popt.solver = nn::kgpose::parse_pose_solver(m.config.eval.pose_solver);  // --set eval.pose_solver=...
  popt.model_keypoints = m.net->model_keypoints();
  // --set eval.icp_iterations=N: each pose refined on its segment's depth points, with every class's model
  // points.
  const IcpOptions icp = icp_options(m.config);
  const std::string model_root = a.models.empty() ? m.config.data.root : a.models;
  ModelSet icp_models;
  if (icp.iterations > 0) icp_models = icp_model_set(model_root, m.config.model.n_classes, icp.iterations);
  const InferResult r = infer_frame(*m.net, net_images, net_K, depth_scale, opt, popt,
                                    static_cast<uint64_t>(a.seed), icp, icp_models);
  since(t0);
  times["preprocess"] = r.times.preprocess;
  times["network"] = r.times.network;
  times["selection"] = r.times.selection;
  times["refine"] = r.times.refine;

  nlohmann::ordered_json j;
  j["checkpoint"] = a.checkpoint;
  j["step"] = m.step;
  j["color"] = a.color;
  j["depth"] = a.depth;
  j["image"] = {{"width", images.rgb.cols}, {"height", images.rgb.rows}};
  j["crop"] = {{"x", crop.x}, {"y", crop.y}, {"width", crop.width}, {"height", crop.height}};
  j["network_input"] = {{"width", m.config.data.image_width},
                        {"height", m.config.data.image_height},
                        {"scale", r.input_scale},
                        {"num_points", m.config.data.n_points}};
  j["intrinsics"] = {{"fx", K(0, 0)}, {"fy", K(1, 1)}, {"cx", K(0, 2)}, {"cy", K(1, 2)}};
  j["depth_scale"] = depth_scale;
  j["valid_depth_pixels"] = r.valid_depth_pixels;
  j["median_depth_m"] =
      std::isfinite(r.median_depth_m) ? nlohmann::ordered_json(r.median_depth_m) : nlohmann::ordered_json();
  if (!r.depth_warning.empty()) {
    j["warning"] = r.depth_warning;
    std::fprintf(stderr, "kgpose_infer: warning: %s\n", r.depth_warning.c_str());
  }
  j["units"] =
      "R: row-major object-to-camera rotation (x_cam = R x_obj + t); t: metres; score: mean predicted "
      "probability of the class over its points";
  j["refinement"] = icp.iterations > 0
                        ? "ICP on each segment's depth pixels, " + std::to_string(icp.iterations) +
                              " iterations (eval.icp_iterations)"
                        : "none (eval.icp_iterations = 0)";
  if (icp.iterations > 0) j["unrefined_detections"] = r.unrefined;  // classes without model points
  j["detections"] = detections_json(r.detections);

  std::string overlay_path;
  if (!a.out.empty()) {
    fs::create_directories(a.out);
    const std::string& root = model_root;
    const ModelSet models = overlay_models(root, r.detections);
    const cv::Mat img = draw_detections(images.rgb, K, r.detections, models, m.net->model_keypoints());
    overlay_path = (fs::path(a.out) / "overlay.png").string();
    data::write_color_png(overlay_path, img);
    j["overlay"] = overlay_path;
    j["overlay_shows"] = models.empty()
                             ? "model keypoints (no models/<class>/points.xyz found; --models ROOT)"
                             : "model points (" + root + "/models) and keypoints of classes without";
  }
  times["total"] = since(total0);
  j["times_s"] = times;

  const std::string text = j.dump(2) + "\n";
  if (a.out.empty()) {
    std::cout << text << std::flush;
  } else {
    const fs::path json = fs::path(a.out) / "poses.json";
    write_text_atomically(json, text);
    std::printf("%-4s %-26s %7s %7s  %s\n", "id", "name", "score", "points", "t (m)");
    for (const auto& d : j["detections"]) {
      std::printf("%-4lld %-26s %7.3f %7lld  %.4f %.4f %.4f\n",
                  static_cast<long long>(d["class_id"].get<int64_t>()), d["name"].get<std::string>().c_str(),
                  d["score"].get<double>(), static_cast<long long>(d["num_points"].get<int64_t>()),
                  d["t"][0].get<double>(), d["t"][1].get<double>(), d["t"][2].get<double>());
    }
    std::fflush(stdout);
    say("wrote " + json.string() + " and " + overlay_path);
  }
  char buf[256];
  std::snprintf(
      buf, sizeof(buf),
      "%zu objects; preprocess %.3f s, network %.3f s, selection %.4f s, refinement %.4f s (%d threads, "
      "%lldx%lld input, %lld points)",
      r.detections.size(), r.times.preprocess, r.times.network, r.times.selection, r.times.refine,
      num_threads(), static_cast<long long>(m.config.data.image_width),
      static_cast<long long>(m.config.data.image_height), static_cast<long long>(m.config.data.n_points));
  say(buf);
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{
      "kgpose_infer: 6D poses of the objects in one RGB-D frame with a trained KGpose checkpoint.\n"
      "  kgpose_infer --checkpoint DIR --color C.png --depth D.png (--intrinsics fx,fy,cx,cy | --meta "
      "M.mat)\n"
      "               [--depth-scale 10000] [--crop none|center] [--out DIR]\n"
      "The frame is resized to the model's input (same aspect ratio, intrinsics scaled alike); --crop "
      "center\n"
      "first cuts a frame of another aspect ratio (e.g. 1280x720 for a 640x480 model) to its centred part.\n"
      "Without --out the JSON goes to stdout; with --out, DIR/poses.json and DIR/overlay.png are written."};
  Args a;
  app.add_option("--checkpoint", a.checkpoint, "checkpoint folder (model.safetensors + state.json)")
      ->required();
  app.add_option("--color", a.color, "colour PNG (8-bit RGB)")->required();
  app.add_option("--depth", a.depth, "depth PNG (16-bit single channel, same size as the colour image)")
      ->required();
  app.add_option("--intrinsics", a.intrinsics, "colour camera fx,fy,cx,cy in pixels of the given images");
  app.add_option("--meta", a.meta, "YCB-Video -meta.mat to take the intrinsics (and factor_depth) from");
  app.add_option(
      "--depth-scale", a.depth_scale,
      "raw depth units per metre (YCB-Video 10000, RealSense/Kinect mm PNGs 1000); default 10000, or "
      "the meta file's factor_depth with --meta");
  app.add_option(
         "--crop", a.crop,
         "none: the frame must have the model's aspect ratio; center: cut the largest centred part of "
         "that aspect ratio (the poses stay in the full frame's camera, the overlay shows the full frame)")
      ->check(CLI::IsMember({"none", "center"}))
      ->capture_default_str();
  app.add_option("--out", a.out, "output folder for poses.json and overlay.png");
  app.add_option("--models", a.models,
                 "dataset root whose models/<class>/points.xyz the overlay draws "
                 "(default: the checkpoint's data.root)");
  app.add_option("--min-points", a.min_points, "points a class needs to be reported")->capture_default_str();
  app.add_option("--seed", a.seed, "seed of the point sampling")->capture_default_str();
  app.add_option("--set", a.overrides, "config override key=value (repeatable)");
  app.add_option("--threads", a.threads, "compute threads (0 = default)");
  CLI11_PARSE(app, argc, argv);
  a.depth_scale_given = app.count("--depth-scale") > 0;
  try {
    return run(a);
  } catch (const std::exception& e) {
    std::cerr << "kgpose_infer: error: " << e.what() << "\n";
    return 1;
  }
}
