// Writes a whole synthetic dataset root in the YCB-Video layout (what data/ycb_video reads): frames,
// models, keypoints, split lists. Used by kgpose_synth and by tests that need a small dataset.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include "data/synth/keypoints.h"
#include "data/synth/scene.h"

namespace kg::data::synth {

/// The layout written: YCB-Video's original one, or the BOP benchmark's (data/synth/bop_writer.h).
enum class SynthFormat { Ycb, Bop };

struct SynthOptions {
  std::filesystem::path out;  ///< dataset root (created)
  SynthFormat format = SynthFormat::Ycb;
  int sequences = 8;  ///< data/0000 … data/NNNN
  int frames = 20;    ///< frames per sequence, ids 000001 …
  uint64_t seed = 0;
  int width = SceneDefaults::width,
      height = SceneDefaults::height;  ///< K1 scaled proportionally from 640×480
  std::vector<int> classes;  ///< class ids to use; empty = all 21 (or, with mesh_dir, the meshes found)
  int test_sequences = -1;  ///< last T sequences → test/keyframe lists; -1 = max(1, N/4) when N ≥ 2, else 0
  /// The V sequences before the test ones → val list (for model selection during training), kept out of
  /// train. 0 = the val list is the test list (the layout of earlier versions).
  int val_sequences = 0;
  std::filesystem::path
      mesh_dir;               ///< user meshes: DIR/<class>.<ext>, DIR/<id>.<ext> or DIR/<class>/textured.obj
  double mesh_scale = 1.0;    ///< multiplies user mesh coordinates (0.001 for millimetres)
  int objects_per_frame = 0;  ///< 0 = random 3..6 per sequence
  /// Camera-to-cluster distance range (m): each sequence's distance is drawn from [fit, max(fit, max_distance
  /// - 0.05)], fit being the distance at which the object cluster fills 90 % of the view height, clamped to
  /// the range (a cluster too wide for max_distance is then partly out of view).
  double min_distance = SceneDefaults::min_distance, max_distance = SceneDefaults::max_distance;
  int threads = 0;  ///< 0 = kg::num_threads()
  KeypointOptions keypoints;
  /// Called after each frame with (frames done, total); from worker threads, serialised by a mutex.
  std::function<void(int, int)> progress;
};

/// Checks the options; throws kg::Error naming the bad option and what is expected.
void validate_options(const SynthOptions& opt);

/// Meshes for the requested classes: built-in procedural ones, replaced by user meshes from mesh_dir where
/// present. Fills `classes_out` with the classes to use. Throws kg::Error for an unknown mesh file name or a
/// bad mesh file (naming it).
ObjectLibrary build_library(const SynthOptions& opt, std::vector<int>& classes_out);

/// Paths of the user meshes in `dir` by class id (0 = none); throws kg::Error naming a file whose name is
/// neither a YCB class name nor an id 1..21, or a class given twice.
std::array<std::filesystem::path, 21> find_user_meshes(const std::filesystem::path& dir);

/// Summary of one run.
struct SynthSummary {
  int frames = 0;
  double seconds_frames = 0;  ///< wall time of frame rendering + writing
  double seconds_total = 0;
  std::vector<std::string> keypoint_methods;  ///< "<class> <method> <detections>" per class
};

/// Generates the dataset: models/<class>/{points.xyz,textured.obj,textured.mtl,texture_map.png},
/// keypoints/{class}_8_kps.txt, _corners.txt, _center.txt and keypoints_info.txt (method per class),
/// data/NNNN/NNNNNN-{color,depth,label}.png, -meta.mat, -box.txt,
/// image_sets/{train,val,trainval,keyframe,classes}.txt, train_data_list.txt and test_data_list.txt; with
/// SynthFormat::Bop the same scenes and keypoints in the BOP layout instead (bop_writer.h). Frames
/// are rendered on `threads` threads; every file depends only on the options (not on the thread count), so
/// equal options give byte-identical files.
SynthSummary generate_dataset(const SynthOptions& opt);

}  // namespace kg::data::synth
