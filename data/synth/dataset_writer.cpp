// Synthetic dataset generation: library, models, keypoints, frames on worker threads, split lists.
#include "data/synth/dataset_writer.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <mutex>
#include <set>
#include <thread>

#include "core/atomic_file.h"
#include "core/check.h"
#include "core/parallel.h"
#include "core/thread_limit.h"
#include "data/image_io.h"
#include "data/object_models.h"
#include "data/synth/bop_writer.h"
#include "data/synth/mesh_io.h"
#include "data/synth/ycb_objects.h"
#include "data/ycb_classes.h"

namespace kg::data::synth {

namespace fs = std::filesystem;

namespace {

/// Runs fn(i) for i in [0, n) on `threads` std::threads pulling indices from a shared counter; the first
/// exception is rethrown on the caller after all threads stop.
void run_parallel(int n, int threads, const std::function<void(int)>& fn) {
  std::atomic<int> next{0};
  std::atomic<bool> failed{false};
  std::exception_ptr error;
  std::mutex m;
  auto worker = [&] {
    for (int i; !failed && (i = next++) < n;) {
      try {
        fn(i);
      } catch (...) {
        std::lock_guard<std::mutex> lock(m);
        if (!error) error = std::current_exception();
        failed = true;
      }
    }
  };
  std::vector<std::thread> pool;
  for (int t = 1; t < std::max(1, std::min(threads, n)); ++t) pool.emplace_back(worker);
  worker();
  for (auto& t : pool) t.join();
  if (error) std::rethrow_exception(error);
}

std::string seq_name(int s) {
  char b[16];
  std::snprintf(b, sizeof b, "%04d", s);
  return b;
}

// One frame in the YCB-Video layout: data/SSSS/FFFFFF-{color,depth,label}.png, -meta.mat, -box.txt.
void write_ycb_frame(const fs::path& root, const FrameId& id, const SynthFrame& fr) {
  const FramePaths p = frame_paths(root, id);
  write_color_png(p.color, fr.color);
  write_depth_png(p.depth, fr.depth);
  write_label_png(p.label, fr.label);
  MetaWriteOptions meta_opt;
  // A fixed header instead of matio's creation time: equal options give byte-identical files.
  meta_opt.header = "MATLAB 5.0 MAT-file, Platform: GLNXA64, Created by: kgpose_synth";
  write_ycb_meta(p.meta, fr.meta, meta_opt);
  write_box_file(p.box, fr.boxes);
}

}  // namespace

void validate_options(const SynthOptions& o) {
  KG_CHECK(!o.out.empty(), "--out: an output folder is required");
  KG_CHECK(o.sequences >= 1 && o.sequences <= 9999, "--sequences: expected 1..9999, got ", o.sequences);
  KG_CHECK(o.frames >= 1 && o.frames <= 999999, "--frames: expected 1..999999, got ", o.frames);
  KG_CHECK(o.width >= 32 && o.height >= 32 && o.width <= 4096 && o.height <= 4096,
           "--width/--height: expected 32..4096, got ", o.width, "x", o.height);
  KG_CHECK(o.test_sequences >= -1 && o.test_sequences <= o.sequences, "--test-sequences: expected 0..",
           o.sequences, " (at most --sequences), got ", o.test_sequences);
  KG_CHECK(o.val_sequences >= 0, "--val-sequences: expected >= 0, got ", o.val_sequences);
  {
    const int T =
        o.test_sequences >= 0 ? o.test_sequences : (o.sequences >= 2 ? std::max(1, o.sequences / 4) : 0);
    KG_CHECK(o.val_sequences + T < o.sequences || o.val_sequences == 0, "--val-sequences: ", o.val_sequences,
             " validation + ", T, " test sequences leave no training sequence of ", o.sequences);
  }
  std::set<int> seen;
  for (int c : o.classes) {
    KG_CHECK(c >= 1 && c <= 21, "--classes: class id ", c, " outside 1..21");
    KG_CHECK(seen.insert(c).second, "--classes: class id ", c, " given twice");
  }
  KG_CHECK(o.objects_per_frame >= 0 && o.objects_per_frame <= 21, "--objects-per-frame: expected 0..21, got ",
           o.objects_per_frame);
  KG_CHECK(o.mesh_scale > 0 && std::isfinite(o.mesh_scale), "--mesh-scale: expected a positive number, got ",
           o.mesh_scale);
  KG_CHECK(o.mesh_dir.empty() || fs::is_directory(o.mesh_dir), "--mesh-dir: ", o.mesh_dir,
           " is not a folder");
  check_thread_count(o.threads, "--threads");
  KG_CHECK(std::isfinite(o.min_distance) && o.min_distance >= 0.1,
           "--min-distance: expected >= 0.1 (m), got ", o.min_distance);
  KG_CHECK(std::isfinite(o.max_distance) && o.max_distance >= o.min_distance + 0.05,
           "--max-distance: expected at least --min-distance + 0.05 (m), got ", o.max_distance,
           " with --min-distance ", o.min_distance);
  // The objects must stay within the depth sensor's range (DepthSensorModel::max_range, 3 m), cluster
  // included.
  KG_CHECK(o.max_distance <= 2.5,
           "--max-distance: expected <= 2.5 (m; the simulated depth sensor reads up to 3 m), got ",
           o.max_distance);
}

std::array<fs::path, 21> find_user_meshes(const fs::path& dir) {
  std::array<fs::path, 21> found{};
  std::vector<fs::directory_entry> entries(fs::directory_iterator(dir), fs::directory_iterator{});
  std::sort(entries.begin(), entries.end(), [](const auto& a, const auto& b) { return a.path() < b.path(); });
  for (const auto& e : entries) {
    fs::path file;
    std::string name;
    if (e.is_directory()) {
      file = e.path() / "textured.obj";
      if (!fs::exists(file)) continue;  // not a model folder
      name = e.path().filename().string();
    } else if (e.is_regular_file()) {
      const std::string ext = e.path().extension().string();
      if (ext == ".mtl" || ext == ".png" || ext == ".jpg" || ext == ".jpeg" || ext == ".txt" || ext == ".md")
        continue;
      file = e.path();
      name = e.path().stem().string();
    } else {
      continue;
    }
    int id = ycb_class_id(name);
    if (id < 0 && !name.empty() && name.find_first_not_of("0123456789") == std::string::npos &&
        name.size() <= 2)
      id = std::stoi(name);
    KG_CHECK(id >= 1 && id <= 21, "--mesh-dir: ", file,
             " is not named after a YCB class (e.g. 025_mug.ply or 14.ply)");
    KG_CHECK(found[id - 1].empty(), "--mesh-dir: class ", ycb_class_name(id),
             " has two meshes: ", found[id - 1], " and ", file);
    found[id - 1] = file;
  }
  return found;
}

ObjectLibrary build_library(const SynthOptions& opt, std::vector<int>& classes) {
  std::array<fs::path, 21> user{};
  if (!opt.mesh_dir.empty()) {
    user = find_user_meshes(opt.mesh_dir);
    if (opt.classes.empty()) {
      for (int c = 1; c <= 21; ++c)
        if (!user[c - 1].empty()) classes.push_back(c);
      KG_CHECK(!classes.empty(), "--mesh-dir: no mesh files found in ", opt.mesh_dir);
    }
  }
  if (classes.empty()) classes = opt.classes;
  if (classes.empty())
    for (int c = 1; c <= 21; ++c) classes.push_back(c);
  ObjectLibrary lib{};
  run_parallel(static_cast<int>(classes.size()), opt.threads > 0 ? opt.threads : num_threads(), [&](int i) {
    const int c = classes[i];
    lib[c - 1] = std::make_shared<const TexturedMesh>(
        user[c - 1].empty() ? make_ycb_object(c) : load_user_mesh(user[c - 1], opt.mesh_scale, 1000u + c));
  });
  return lib;
}

SynthSummary generate_dataset(const SynthOptions& opt) {
  validate_options(opt);
  const auto t0 = std::chrono::steady_clock::now();
  const int threads = opt.threads > 0 ? opt.threads : num_threads();
  SynthSummary summary;
  std::vector<int> classes;
  const ObjectLibrary lib = build_library(opt, classes);
  const bool bop = opt.format == SynthFormat::Bop;
  fs::create_directories(opt.out / "models");
  fs::create_directories(opt.out / "keypoints");
  if (!bop) fs::create_directories(opt.out / "image_sets");

  SceneOptions so;
  so.width = opt.width;
  so.height = opt.height;
  so.K = default_intrinsics(opt.width, opt.height);
  so.classes = classes;
  so.objects_per_frame = opt.objects_per_frame;
  so.min_distance = opt.min_distance;
  so.max_distance = opt.max_distance;
  BopSceneWriter bop_writer(opt.out, lib, so);
  if (bop) {
    std::array<bool, 21> user{};
    if (!opt.mesh_dir.empty()) {
      const std::array<fs::path, 21> found = find_user_meshes(opt.mesh_dir);
      for (int c = 1; c <= 21; ++c) user[c - 1] = !found[c - 1].empty();
    }
    bop_writer.write_models(classes, user);
  }

  // Models and keypoints, one class per task.
  std::vector<std::string> kp_info(classes.size());
  run_parallel(static_cast<int>(classes.size()), threads, [&](int i) {
    const int c = classes[i];
    const std::string name(ycb_class_name(c));
    const TexturedMesh& m = *lib[c - 1];
    Generator g = Generator::derive(opt.seed, {0x901475, static_cast<uint64_t>(c)});
    if (!bop) {
      write_textured_obj(opt.out / "models" / name, m);  // creates the folder
      write_xyz_file(opt.out / "models" / name / "points.xyz", sample_surface_points(m, 2620, g));
    }
    const KeypointResult kp = compute_keypoints(m, opt.keypoints);
    write_keypoint_files(opt.out / "keypoints", name, kp);
    kp_info[i] = name + " " + kp.method + " detections=" + std::to_string(kp.detections) +
                 " views=" + std::to_string(kp.views_used);
  });
  std::string info =
      "# class method pooled-3D-SIFT-detections usable-views (surface-fps = fallback: too few SIFT points)\n";
  for (const auto& s : kp_info) info += s + "\n";
  write_text_atomically(opt.out / "keypoints" / "keypoints_info.txt", info);
  summary.keypoint_methods = kp_info;

  // Splits: the last T sequences are the test / keyframe set, the V before them the validation set.
  const int T = opt.test_sequences >= 0 ? opt.test_sequences
                                        : (opt.sequences >= 2 ? std::max(1, opt.sequences / 4) : 0);
  const int V = opt.val_sequences;
  auto split_of = [&](int s) {
    return s >= opt.sequences - T ? "test" : s >= opt.sequences - T - V ? "val" : "train_pbr";
  };
  std::vector<SceneLayout> layouts(opt.sequences);
  run_parallel(opt.sequences, threads, [&](int s) { layouts[s] = make_layout(lib, so, opt.seed, s); });
  if (!bop)
    for (int s = 0; s < opt.sequences; ++s) fs::create_directories(opt.out / "data" / seq_name(s));

  const auto t1 = std::chrono::steady_clock::now();
  const int total = opt.sequences * opt.frames;
  std::mutex progress_mutex;
  int done = 0;
  run_parallel(total, threads, [&](int i) {
    const int s = i / opt.frames, f = i % opt.frames;
    const SynthFrame fr = render_frame(lib, layouts[s], so, opt.seed, s, f);
    if (bop) {
      bop_writer.add_frame(split_of(s), s, f + 1, fr);
    } else {
      write_ycb_frame(opt.out, FrameId{s, f + 1}, fr);
    }
    std::lock_guard<std::mutex> lock(progress_mutex);
    ++done;
    if (opt.progress) opt.progress(done, total);
  });
  const auto t2 = std::chrono::steady_clock::now();

  summary.frames = total;
  summary.seconds_frames = std::chrono::duration<double>(t2 - t1).count();
  if (bop) {
    bop_writer.finish("test");
    summary.seconds_total = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    return summary;
  }
  std::vector<FrameId> train, val, test, all;
  for (int s = 0; s < opt.sequences; ++s)
    for (int f = 1; f <= opt.frames; ++f) {
      const FrameId id{s, f};
      if (s >= opt.sequences - T)
        test.push_back(id);
      else if (s >= opt.sequences - T - V)
        val.push_back(id);
      else
        train.push_back(id);
      all.push_back(id);
    }
  write_split_list(opt.out / "image_sets" / "train.txt", train, false);
  write_split_list(opt.out / "image_sets" / "val.txt", V > 0 ? val : test, false);
  write_split_list(opt.out / "image_sets" / "keyframe.txt", test, false);
  write_split_list(opt.out / "image_sets" / "trainval.txt", all, false);
  write_split_list(opt.out / "train_data_list.txt", train, true);
  write_split_list(opt.out / "test_data_list.txt", test, true);
  // classes.txt as YCB-Video has it: line k names class id k, all 21 whichever classes were generated.
  std::string class_names;
  for (std::string_view n : kYcbClassNames) class_names += std::string(n) + "\n";
  write_text_atomically(opt.out / "image_sets" / "classes.txt", class_names);

  summary.seconds_total = std::chrono::duration<double>(t2 - t0).count();
  return summary;
}

}  // namespace kg::data::synth
