// Pose refinement by ICP (iterative closest point) of an object's model points onto the camera-frame points
// of its predicted segment: an inference option after the network (PoseCNN, DenseFusion and FFB6D report
// results with and without such a depth refinement), off by default (eval.icp_iterations = 0, the paper's
// pipeline).
#pragma once

#include <cstdint>
#include <map>
#include <vector>

#include <Eigen/Core>

#include "core/tensor.h"
#include "eval/pose_metrics.h"
#include "eval/scoring.h"
#include "nn/kgpose/kgpose_net.h"

namespace kg::eval {

struct IcpOptions {
  int64_t iterations = 0;       // 0: no refinement
  double max_distance = 0.02;   // metres: a pair farther apart is never an inlier
  double min_distance = 0.004;  // metres: the inlier gate never closes below this (depth noise)
  double gate_factor = 2.5;     // the gate: gate_factor x the median pair distance, within [min, max]
  int64_t min_inliers = 12;     // fewer inlier pairs: stop and keep the pose reached so far
  int64_t max_points = 600;     // scene points used (an even subsample of a larger segment)
};

struct IcpResult {
  Pose pose;               // the refined pose (the initial one when no iteration was accepted)
  int64_t iterations = 0;  // iterations whose fit was accepted
  int64_t inliers = 0;     // inlier pairs of the last accepted fit
  double rms = 0;          // metres: root mean square distance of those pairs after the fit
  bool converged = false;  // the last step moved less than 1e-5 m and 1e-4 rad
};

/// Point-to-point ICP: each scene point (camera frame, metres) is paired with the model point nearest to it
/// under the current pose (scene -> model, so a partial view matches the visible side); pairs beyond the gate
/// are left out (other objects' points in the segment, the table); the rigid least-squares fit of the inliers
/// (Kabsch) gives the next pose. Stops after opt.iterations, on convergence, or when fewer than
/// opt.min_inliers pairs are inliers. Throws kg::Error when the model is empty, the initial pose or a scene
/// point is not finite, or the options are out of range.
IcpResult refine_icp(const ModelPoints& model, const std::vector<Eigen::Vector3d>& scene, const Pose& init,
                     const IcpOptions& opt);

/// Camera-frame points of the segment of class `cls` in sample b: every pixel with measured depth whose
/// nearest sampled point is labelled cls (in.dense_points / dense_nearest, as the object encoder reads it),
/// or, without dense points, the sampled points labelled cls (in.points). labels: the (B, N) i64 labels the
/// pose branch used (KGposeOutputs::pose_labels).
std::vector<Eigen::Vector3d> segment_points(const nn::kgpose::KGposeInputs& in, const Tensor& labels,
                                            int64_t b, int64_t cls);

/// Refines every detection of every sample with refine_icp on its segment's points (segment_points). A
/// detection of a class without a model in `models` keeps its pose; returns how many did. No-op when
/// opt.iterations == 0.
int64_t refine_detections(std::vector<std::vector<nn::kgpose::DetectedPose>>& detections,
                          const nn::kgpose::KGposeInputs& in, const Tensor& labels, const ModelSet& models,
                          const IcpOptions& opt);

}  // namespace kg::eval
