// SIFT-FPS object keypoints as FFB6D generates them (reference/facts.md §1.8), but reproducible: render views
// on a sphere with our rasteriser, detect SIFT keypoints (OpenCV), back-project them through the z-buffer
// into the object frame, pool, and pick 8 by farthest point sampling from a FIXED seed. Also the 8 box
// corners.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include "data/object_models.h"
#include "data/synth/mesh.h"

namespace kg::data::synth {

struct KeypointOptions {
  int num_keypoints = 8;
  /// Views: polar angles linspace(0.1, π, n_polar + 1) without the last, azimuths linspace(0, 2π, n_azimuth +
  /// 1) without the last (FFB6D's default 3 × 3 = 9 views).
  int n_polar = 3, n_azimuth = 3;
  /// Render camera: K = [focal 0 w/2; 0 focal h/2; 0 0 1] at width × height (FFB6D: 700, 640×480); distance
  /// r / 0.035 × 0.18 with r = half the bounding-box diagonal (FFB6D's formula).
  double focal = 700;
  int width = 640, height = 480;
  /// Views with fewer foreground pixels are skipped (FFB6D: 500).
  int min_foreground = 500;
  /// Fewer pooled SIFT points than this → fall back to FPS over `surface_points` sampled surface points.
  int min_detections = 32;
  int surface_points = 2600;
  /// Seeds the first FPS pick (FFB6D uses srand(time), so its files are not reproducible).
  uint64_t seed = 0;
};

struct KeypointResult {
  Points3 keypoints;  ///< (num_keypoints, 3) object frame, metres
  Points3 corners;    ///< (8, 3) axis-aligned box corners, FFB6D's order (see bbox_corners)
  Eigen::Vector3d center = Eigen::Vector3d::Zero();  ///< mean of the corners
  std::string method;                                ///< "sift-fps" or "surface-fps" (fallback)
  int detections = 0;                                ///< pooled 3-D SIFT points
  int views_used = 0;
};

/// The 8 corners of the mesh's axis-aligned box in the order (minx,miny,minz), (minx,miny,maxz),
/// (minx,maxy,minz), (minx,maxy,maxz), (maxx,miny,minz), …, (maxx,maxy,maxz) (FFB6D get_3D_bbox).
Points3 bbox_corners(const TexturedMesh& mesh);

/// Indices of k points chosen by farthest point sampling, starting at index `first`. Throws kg::Error when
/// k > pts.rows() or first is out of range.
std::vector<int> farthest_point_sampling(const Points3& pts, int k, int first);

/// Pooled SIFT detections back-projected into the object frame (before FPS), over all usable views.
Points3 sift_points_3d(const TexturedMesh& mesh, const KeypointOptions& opt, int* views_used = nullptr);

/// Keypoints + corners of a mesh. Deterministic for (mesh, opt). Single-threaded (OpenCV may use its own
/// threads inside SIFT; the result does not depend on them).
KeypointResult compute_keypoints(const TexturedMesh& mesh, const KeypointOptions& opt);

/// Writes `dir/{name}_8_kps.txt` (num_keypoints rows; the name keeps "_8_" only when there are 8),
/// `dir/{name}_corners.txt` and `dir/{name}_center.txt`, atomically; creates dir.
void write_keypoint_files(const std::filesystem::path& dir, const std::string& name, const KeypointResult& r);

}  // namespace kg::data::synth
