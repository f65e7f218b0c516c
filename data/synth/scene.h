// Synthetic YCB-like scenes: objects resting on a textured support plane (one static layout per sequence),
// a camera moving around them frame by frame, lighting variation, rendering and sensor simulation.
// Does not write files (dataset_writer.h does).
#pragma once

#include <array>
#include <memory>
#include <vector>

#include <Eigen/Geometry>
#include <opencv2/core/mat.hpp>

#include "core/random.h"
#include "data/synth/depth_sensor.h"
#include "data/synth/mesh.h"
#include "data/synth/rasterizer.h"
#include "data/ycb_meta.h"
#include "data/ycb_split.h"

namespace kg::data::synth {

/// Meshes of the 21 classes (index class_id - 1); null when a class is not available. Shared read-only by
/// the rendering threads.
using ObjectLibrary = std::array<std::shared_ptr<const TexturedMesh>, 21>;

/// One object placed in a sequence's world frame (z up, the support plane is z = 0).
struct PlacedObject {
  int cls = 0;
  Eigen::Isometry3d world_from_object = Eigen::Isometry3d::Identity();
};

/// A sequence: static objects on a plane, plus the camera trajectory and lighting parameters.
struct SceneLayout {
  std::vector<PlacedObject> objects;
  std::shared_ptr<const TexturedMesh> plane;  // textured support plane, z = 0
  Eigen::Vector3f background = Eigen::Vector3f(0.5f, 0.5f, 0.5f);
  // Camera orbit: azimuth az0 + az_rate·frame, elevation and distance oscillating around el0 / dist0.
  double az0 = 0, az_rate = 0, el0 = 0.8, el_amp = 0.1, dist0 = 0.9, dist_amp = 0.05, phase = 0;
  Eigen::Vector3d target = Eigen::Vector3d::Zero();
  Eigen::Vector3d light_dir_world = Eigen::Vector3d(0.3, 0.2, 1.0);  // towards the light
};

/// Defaults shared by SceneOptions and the dataset writer's SynthOptions (dataset_writer.h).
struct SceneDefaults {
  static constexpr int width = 640, height = 480;                  ///< YCB-Video's image size
  static constexpr double min_distance = 0.6, max_distance = 1.3;  ///< camera-to-target distance range (m)
};

struct SceneOptions {
  int width = SceneDefaults::width, height = SceneDefaults::height;
  Eigen::Matrix3d K;          ///< camera intrinsics at width × height
  std::vector<int> classes;   ///< classes to draw from (ids, each must be in the library)
  int objects_per_frame = 0;  ///< objects per sequence; 0 = random in [3, 6] (capped by classes.size())
  double min_distance = SceneDefaults::min_distance,
         max_distance = SceneDefaults::max_distance;  ///< camera-to-target distance range (m)
  DepthSensorModel sensor;
};

/// K1 of YCB-Video (reference/facts.md §1.4) scaled from 640×480 to width × height.
Eigen::Matrix3d default_intrinsics(int width, int height);

/// The six resting faces of a bounding box: face k's rotation takes an object axis to world -z (0: the
/// natural -z face, 1: +z, 2/3: ±90° about x, 4/5: ±90° about y). Throws kg::Error for k outside 0..5.
Eigen::Matrix3d rest_rotation(int face);

/// Faces the object would stay on: the centre of mass (area-weighted), projected on the plane, lies inside
/// the box of the contact points (vertices within 3 mm of the lowest) by a margin of 10 % of the object's
/// extent along each axis. Excludes a mug on its handle, for example. The natural face 0 always comes first.
std::vector<int> stable_rest_faces(const TexturedMesh& mesh);

/// Places the objects of sequence `sequence` without interpenetration: each rests on the plane on one of its
/// bounding-box faces (its natural -z face most often) at a random yaw, and oriented footprint rectangles
/// may not overlap. Which classes a sequence gets comes from a stream of independent seeded shuffles of
/// opt.classes, so consecutive sequences together cover every class about equally often, in changing company.
/// Deterministic for (seed, sequence).
SceneLayout make_layout(const ObjectLibrary& lib, const SceneOptions& opt, uint64_t seed, int sequence);

/// Everything one frame produces.
struct SynthFrame {
  cv::Mat color;  ///< CV_8UC3 RGB
  cv::Mat depth;  ///< CV_16UC1, factor_depth units
  cv::Mat label;  ///< CV_8UC1 class ids
  YcbMeta meta;
  std::vector<Box2d> boxes;        ///< projected model extents, clipped to the image
  std::vector<float> clean_depth;  ///< noise-free rendered depth (m), for checks
};

/// World→camera transform of frame `frame` of the layout (OpenCV camera axes), before per-frame jitter.
Eigen::Isometry3d camera_from_world(const SceneLayout& layout, int frame);

/// Renders frame `frame` of a sequence: camera pose, lighting, colour (shaded, exposure, blur, noise),
/// depth (sensor model), label and the meta fields. Randomness from Generator::derive(seed, {sequence,
/// frame}).
SynthFrame render_frame(const ObjectLibrary& lib, const SceneLayout& layout, const SceneOptions& opt,
                        uint64_t seed, int sequence, int frame);

}  // namespace kg::data::synth
