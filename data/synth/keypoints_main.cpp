// kgpose_keypoints: SIFT-FPS keypoints, box corners and centre for one mesh or for every model of a dataset
// root.
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iostream>

#include <CLI/CLI.hpp>
#include <opencv2/core/utility.hpp>

#include "core/check.h"
#include "data/synth/keypoints.h"
#include "data/synth/mesh_io.h"
#include "data/ycb_classes.h"

namespace fs = std::filesystem;

namespace {

void run_one(const fs::path& mesh_path, const std::string& name, double scale, const fs::path& out_dir,
             const kg::data::synth::KeypointOptions& kopt) {
  using namespace kg::data::synth;
  const TexturedMesh mesh = load_user_mesh(mesh_path, scale, 7u);
  const KeypointResult r = compute_keypoints(mesh, kopt);
  write_keypoint_files(out_dir, name, r);
  std::printf("%s: %s (%d pooled SIFT points from %d views) -> %s/%s_%d_kps.txt, %s_corners.txt\n",
              name.c_str(), r.method.c_str(), r.detections, r.views_used, out_dir.string().c_str(),
              name.c_str(), static_cast<int>(r.keypoints.rows()), name.c_str());
}

}  // namespace

int main(int argc, char** argv) {
  kg::data::synth::KeypointOptions kopt;
  std::string mesh, name, out, root;
  double scale = 1.0;
  CLI::App app{"kgpose_keypoints: SIFT-FPS object keypoints (FFB6D's method, reproducible) plus box corners"};
  app.add_option("--mesh", mesh, "mesh file (any format assimp reads: obj, ply, stl, glb, ...)");
  app.add_option("--name", name,
                 "object name for the output files (default: the mesh file's stem, or its folder "
                 "name for textured.obj)");
  app.add_option("--out", out,
                 "output folder (default: ROOT/keypoints with --root, else the current folder)");
  app.add_option("--root", root, "dataset root: process every ROOT/models/<class>/textured.obj");
  app.add_option("--scale", scale, "factor from mesh units to metres (0.001 for mm)")->capture_default_str();
  app.add_option("--num", kopt.num_keypoints, "number of keypoints")->capture_default_str();
  app.add_option("--views-polar", kopt.n_polar, "polar view rings")->capture_default_str();
  app.add_option("--views-azimuth", kopt.n_azimuth, "views per ring")->capture_default_str();
  app.add_option("--seed", kopt.seed, "seed of the first FPS pick")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  app.add_option("--min-detections", kopt.min_detections,
                 "fewer pooled SIFT points -> FPS over surface points")
      ->capture_default_str();
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }
  // Our own threads split the work; OpenCV's pool inside SIFT/blur would only oversubscribe the cores.
  cv::setNumThreads(1);
  try {
    KG_CHECK(mesh.empty() != root.empty(), "give exactly one of --mesh FILE or --root ROOT");
    KG_CHECK(kopt.num_keypoints >= 1 && kopt.num_keypoints <= 64, "--num: expected 1..64, got ",
             kopt.num_keypoints);
    KG_CHECK(kopt.n_polar >= 1 && kopt.n_azimuth >= 1, "--views-polar/--views-azimuth: expected >= 1");
    KG_CHECK(kopt.min_detections >= 0, "--min-detections: expected >= 0, got ", kopt.min_detections);
    KG_CHECK(scale > 0 && std::isfinite(scale), "--scale: expected a factor > 0 (0.001 for mm), got ", scale);
    if (!mesh.empty()) {
      const fs::path p(mesh);
      if (name.empty())
        name = p.filename() == "textured.obj" ? p.parent_path().filename().string() : p.stem().string();
      run_one(p, name, scale, out.empty() ? fs::path(".") : fs::path(out), kopt);
    } else {
      const fs::path models = fs::path(root) / "models";
      KG_CHECK(fs::is_directory(models), "--root: ", models, " is not a folder");
      const fs::path od = out.empty() ? fs::path(root) / "keypoints" : fs::path(out);
      int n = 0;
      for (int c = 1; c <= kg::data::kNumYcbObjects; ++c) {
        const fs::path m = models / std::string(kg::data::ycb_class_name(c)) / "textured.obj";
        if (!fs::exists(m)) continue;
        run_one(m, std::string(kg::data::ycb_class_name(c)), scale, od, kopt);
        ++n;
      }
      KG_CHECK(n > 0, "--root: no ", models.string(), "/<class>/textured.obj found");
    }
  } catch (const std::exception& e) {
    std::fprintf(stderr, "kgpose_keypoints: error: %s\n", e.what());
    return 1;
  }
  return 0;
}
