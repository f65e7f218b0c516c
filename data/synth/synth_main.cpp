// kgpose_synth: generate a synthetic dataset root in the YCB-Video or BOP layout (the project's built-in
// dataset).
#include <chrono>
#include <cstdio>
#include <iostream>

#include <CLI/CLI.hpp>
#include <opencv2/core/utility.hpp>

#include "core/check.h"
#include "core/parallel.h"
#include "data/synth/dataset_writer.h"

int main(int argc, char** argv) {
  using kg::data::synth::SynthOptions;
  SynthOptions opt;
  std::string out, mesh_dir, format = "ycb";
  bool quiet = false;
  CLI::App app{"kgpose_synth: synthetic YCB-Video-format scenes (procedural YCB objects or your meshes)"};
  app.add_option("--out", out, "dataset root to write (created)")->required();
  app.add_option("--format", format,
                 "layout: ycb (YCB-Video's original) or bop (the BOP benchmark's: models/obj_*.ply, "
                 "train_pbr/ val/ test/ scenes with their JSON files)")
      ->check(CLI::IsMember({"ycb", "bop"}))
      ->capture_default_str();
  app.add_option("--sequences", opt.sequences, "number of sequences data/0000 ...")->capture_default_str();
  app.add_option("--frames", opt.frames, "frames per sequence")->capture_default_str();
  app.add_option("--seed", opt.seed, "random seed (equal options and seed give byte-identical files)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  app.add_option("--width", opt.width, "image width (K1 is scaled from 640x480)")->capture_default_str();
  app.add_option("--height", opt.height, "image height")->capture_default_str();
  app.add_option("--classes", opt.classes,
                 "class ids 1..21 to use, comma separated (default: all, or those in --mesh-dir)")
      ->delimiter(',');
  app.add_option("--test-sequences", opt.test_sequences,
                 "the last T sequences form the test/keyframe split (default max(1, N/4))");
  app.add_option("--val-sequences", opt.val_sequences,
                 "the V sequences before the test ones form the val split, kept out of train (0: val = test)")
      ->capture_default_str();
  app.add_option("--mesh-dir", mesh_dir,
                 "folder of user meshes named by class: <class>.<ext>, <id>.<ext> or <class>/textured.obj");
  app.add_option("--mesh-scale", opt.mesh_scale, "factor from mesh file units to metres (0.001 for mm)")
      ->capture_default_str();
  app.add_option("--objects-per-frame", opt.objects_per_frame, "objects per sequence (0 = random 3..6)")
      ->capture_default_str();
  app.add_option("--min-distance", opt.min_distance, "closest camera-to-cluster distance (m)")
      ->capture_default_str();
  app.add_option(
         "--max-distance", opt.max_distance,
         "farthest camera-to-cluster distance (m); each sequence draws from [fit, max - 0.05], fit (clamped "
         "to the range) being the distance at which the objects fill the view")
      ->capture_default_str();
  app.add_option("--threads", opt.threads, "worker threads (0 = all cores)")->capture_default_str();
  app.add_option("--kp-views", opt.keypoints.n_azimuth, "keypoint views per polar ring (FFB6D: 3)")
      ->capture_default_str();
  app.add_flag("--quiet", quiet, "no progress output");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }
  // Our own threads split the work; OpenCV's pool inside SIFT/blur would only oversubscribe the cores.
  cv::setNumThreads(1);
  opt.out = out;
  opt.mesh_dir = mesh_dir;
  opt.format = format == "bop" ? kg::data::synth::SynthFormat::Bop : kg::data::synth::SynthFormat::Ycb;
  const int threads = opt.threads > 0 ? opt.threads : kg::num_threads();
  const auto start = std::chrono::steady_clock::now();
  if (!quiet) {
    opt.progress = [start](int done, int total) {
      const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
      if (done == total || done % 4 == 0)
        std::fprintf(stderr, "\r[kgpose_synth] frame %d/%d  (%.1f s)%s", done, total, s,
                     done == total ? "\n" : "");
    };
  }
  try {
    if (!quiet)
      std::fprintf(stderr, "[kgpose_synth] %d sequences x %d frames at %dx%d on %d threads -> %s\n",
                   opt.sequences, opt.frames, opt.width, opt.height, threads, out.c_str());
    const auto sum = kg::data::synth::generate_dataset(opt);
    if (!quiet) {
      for (const auto& k : sum.keypoint_methods)
        std::fprintf(stderr, "[kgpose_synth] keypoints: %s\n", k.c_str());
      std::fprintf(
          stderr,
          "[kgpose_synth] %d frames in %.2f s (%.2f frames/s); total %.2f s with models and keypoints\n",
          sum.frames, sum.seconds_frames, sum.frames / std::max(1e-9, sum.seconds_frames), sum.seconds_total);
    }
  } catch (const std::exception& e) {
    std::fprintf(stderr, "\nkgpose_synth: error: %s\n", e.what());
    return 1;
  }
  return 0;
}
