// The assembled KGpose network (paper §II, design.md "Data flow" and "Decisions"):
//   RGB branch (ResNet34-PSP) <-> attentional bidirectional fusion at FFB6D's 4 encoder and 3 decoder stages
//   <-> point branch (RandLA-Net); every stage's RGB-D feature with attentional short skips (previous stage,
//   resampled with the RandLA tables) and long skips (decoder stage <-> encoder stage of the same point
//   count); the final RGB-D feature at all N points -> segmentation head and keypoint-offset head
//   -> keypoint-graph embedding (voted keypoints ⊕ the class's model keypoints) ⊕ final RGB-D feature
//   -> local graph embedding (dense + sparse k-NN graphs in feature space) -> per-segment avg/max pooling
//   -> rotation head (6D -> R) and translation head (residual on the voted keypoint centre): one pose
//   candidate per point -> per-object selection (paper §"Selecting").
#pragma once

#include <array>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "core/random.h"
#include "nn/kgpose/attention.h"
#include "nn/kgpose/fusion.h"
#include "nn/kgpose/graph_embedding.h"
#include "nn/kgpose/heads.h"
#include "nn/kgpose/object_encoder.h"
#include "nn/kgpose/pspnet.h"
#include "nn/kgpose/randla_net.h"
#include "nn/module.h"

namespace kg::nn::kgpose {

/// Every width, k, layer count and size of the network. The defaults are the paper's setting (paper());
/// small() is the preset of the tests and the built-in synthetic demo.
struct KGposeConfig {
  int64_t num_classes = 22;  // segmentation classes including background
  int64_t num_keypoints = 8;
  int64_t num_points = 12800;  // N (the network checks the inputs against it)
  int64_t image_height = 480, image_width = 640;

  // RGB branch (FFB6D's ResNet34-PSP): every channel count scaled by rgb_width_mult.
  double rgb_width_mult = 1.0;
  double rgb_drop_1 = 0.3, rgb_drop_2 = 0.15;
  std::string pretrained_backbone;  // converted ImageNet ResNet34 (.safetensors); empty: random init

  // Point branch (FFB6D's RandLA-Net for YCB); randla.num_points is set from num_points.
  RandlaConfig randla;

  // RGB-D features: channels of the 4 encoder stages, the 3 decoder stages and the final one (all N points).
  std::array<int64_t, 4> ds_rgbd_channels{64, 128, 256, 512};
  std::array<int64_t, 3> up_rgbd_channels{256, 128, 64};
  int64_t final_rgbd_channels = 128;
  int64_t attention_reduction = 16;
  int64_t attention_spatial_kernel = 7;
  bool short_skips = true, long_skips = true;  // ablation switches
  double bn_momentum = 0.1;                    // every BatchNorm outside RandLA-Net (PyTorch convention)

  // Heads (shared MLPs: hidden 1x1 conv + BN + Mish, then a linear 1x1 conv).
  std::vector<int64_t> seg_hidden{128, 128, 128};
  std::vector<int64_t> kp_hidden{128, 128, 128};
  int64_t kp_graph_channels = 64;  // keypoint-graph embedding (eq. 4)
  // Local graph embedding.
  int64_t graph_width = 64, graph_layers = 3, graph_k = 16, graph_sparse_ratio = 4, graph_out = 128;
  bool pool_background = false;  // include the background segment in the per-segment pooling
  std::vector<int64_t> rot_hidden{128, 128};
  std::vector<int64_t> trans_hidden{128, 128};
  // Object-level rotation encoder (not the paper's; object_encoder.h): widths of its shared point MLP. Empty
  // (the default): the paper's rotation head on the pooled local graph feature. Non-empty: the rotation comes
  // from the encoder's pooled feature of each segment and the class (its MLP's hidden widths: rot_hidden),
  // and rot_head is not built.
  std::vector<int64_t> object_encoder;
  bool object_translation =
      false;  // with object_encoder: t from it too (segment mean + offset), not trans_head
  bool object_inplane_augment = false;  // with object_encoder: its in-plane rotation augmentation in training
  double object_outlier_factor = 0;     // with object_encoder: ObjectPoseEncoder::Options::outlier_factor
  bool object_dense =
      false;  // with object_encoder: at inference it reads every pixel of a segment (KGposeInputs)
  bool object_normals = true;  // with object_encoder: ObjectPoseEncoder::Options::normals
  // Not the paper's: a segmentation head on the RGB branch's full-resolution feature map (every pixel, hidden
  // widths seg_hidden), an auxiliary loss that gives the RGB features the labels of all H·W pixels, not only
  // of the N sampled points. KGposeOutputs::pixel_seg_logits; the point segmentation is unchanged.
  bool pixel_seg_head = false;

  static KGposeConfig paper() { return {}; }
  /// 1/4 of the widths (attention reduction 4), 120x160 images, 2,048 points, 2 graph layers with k = 8.
  static KGposeConfig small();
  /// Throws kg::Error naming the field and the allowed range.
  void validate() const;
};

/// The network's inputs for a batch of B samples (model/batch_tensors.h makes them from a data::Batch).
/// N_0 = N, N_{i+1} = N_i / randla.sub_sampling_ratio[i]; the index tables are i64 and constants.
struct KGposeInputs {
  Tensor rgb;     // (B, 3, H, W) f32, normalised
  Tensor points;  // (B, N, in_c) f32: xyz (m), rgb/255, normal (the first 3 columns are the camera-frame xyz)
  Tensor choose;  // (B, N) i64: flat pixel index v·W + u of every point
  RandlaInputs randla;  // features (B, in_c, N) and xyz / neigh_idx / sub_idx / interp_idx of every level
  std::array<Tensor, 4> r2p_ds;  // (B, N_{i+1}, K) pixels of the stride-s_i map nearest to each sub point
  std::array<Tensor, 4> p2r_ds;  // (B, H_i·W_i, 1) nearest sub point of each pixel of that map
  std::array<Tensor, 3> r2p_up;  // (B, N_{3-j}, K) pixels of decoder stage j's map
  std::array<Tensor, 3> p2r_up;  // (B, H_j·W_j, 1) nearest level-(3-j) point of each pixel
  /// (B, N) i64 ground-truth labels; when defined, the pose branch (model keypoints, segment pooling) uses
  /// them (training); when undefined, the predicted labels (argmax of the segmentation) are used (inference).
  Tensor labels;
  /// Optional (data::Sample::dense_points / dense_nearest): every pixel as a point (B, H·W, 9) and its
  /// nearest sampled point (B, H·W) i64, −1 without measured depth. When defined and the network has an
  /// object encoder with object_dense, the encoder reads each segment's pixels at inference (eval mode); a
  /// segment without a measured pixel keeps the encoding of its sampled points.
  Tensor dense_points, dense_nearest;
};

struct KGposeOutputs {
  Tensor seg_logits;        // (B, num_classes, N)
  Tensor kp_offsets;        // (B, num_keypoints, N, 3): point − keypoint (the loss layout)
  Tensor kp_votes;          // (B, N, num_keypoints, 3): voted camera-frame keypoints, point − offset
  Tensor kp_center;         // (B, N, 3): mean of each point's voted keypoints
  Tensor R;                 // (B, N, 3, 3): rotation candidate of every point
  Tensor t;                 // (B, N, 3): translation candidate of every point (m)
  Tensor pose_labels;       // (B, N) i64: the labels the pose branch used (ground truth or predicted)
  Tensor rgbd;              // (B, final_rgbd_channels, N): the final RGB-D feature
  Tensor pixel_seg_logits;  // (B, num_classes, H·W) with pixel_seg_head, else undefined
};

/// One detected object of one sample.
struct DetectedPose {
  int64_t cls = 0;            // class id in [1, num_classes)
  std::array<double, 9> R{};  // row-major 3x3 object -> camera rotation
  std::array<double, 3> t{};  // metres
  double score = 0;           // mean predicted probability of cls over the segment's points
  int64_t num_points = 0;     // points predicted as cls
};

/// How an object's pose is taken from the network's outputs.
///  - regression (the paper): the rotation / translation candidates nearest to the segment's mean
///    (select_object_pose);
///  - keypoints (FFB6D's solver, not the paper's): each keypoint's votes averaged over the segment, then the
///    least-squares rigid fit of the model keypoints onto them (fit_rigid).
enum class PoseSolver { regression, keypoints };

/// "regression" / "keypoints" -> PoseSolver, or nullopt for any other name.
std::optional<PoseSolver> find_pose_solver(const std::string& name);
/// The accepted names, for messages: "regression (the paper's) or keypoints (least-squares fit)".
const char* pose_solver_choices();
/// find_pose_solver, throwing kg::Error naming the allowed values for an unknown name.
PoseSolver parse_pose_solver(const std::string& name);

struct PredictOptions {
  int64_t min_points = 1;  // a class needs at least this many predicted points to be reported
  PoseSolver solver = PoseSolver::regression;
  /// (C, K, 3) model keypoints, needed by PoseSolver::keypoints (KGposeNet::predict supplies its own).
  Tensor model_keypoints;
};

/// The selection step of predict() on the outputs of a forward already made (so callers can time the network
/// and the selection apart): one detection per class in [1, C) with at least min_points points of
/// out.pose_labels, pose by opt.solver, score = mean softmax probability of the class over its points.
/// Returns [b] = detections of sample b by class id. Throws kg::Error when the tensors are missing or not
/// (B, C, N) / (B, N), or a label is outside [0, C).
std::vector<std::vector<DetectedPose>> select_detections(const KGposeOutputs& out,
                                                         const PredictOptions& opt = {});

class KGposeNet : public Module {
 public:
  /// Builds the network (and loads cfg.pretrained_backbone when set). Throws kg::Error on an invalid config.
  KGposeNet(const KGposeConfig& cfg, Generator& gen);

  /// The full forward. Throws kg::Error naming the input and the expected shape on any mismatch
  /// (B, N, H, W, table sizes, dtypes). The model keypoints are whatever set_model_keypoints() stored (zeros
  /// until then; the trainer and load_model() set them).
  KGposeOutputs forward(const KGposeInputs& in) const;

  /// Inference: eval mode is the caller's (module.eval()); runs forward without autograd on the predicted
  /// labels, then select_detections -> [b] = the detections of sample b, by class id.
  std::vector<std::vector<DetectedPose>> predict(const KGposeInputs& in,
                                                 const PredictOptions& opt = {}) const;

  /// The model keypoints of every class (num_classes, num_keypoints, 3) f32 in the object frame (metres);
  /// row 0 (background) is any value (zeros). Stored as the buffer "model_keypoints" so that checkpoints
  /// carry them. Throws kg::Error on a wrong shape.
  void set_model_keypoints(const Tensor& kps);
  const Tensor& model_keypoints() const { return model_keypoints_; }
  bool has_model_keypoints() const;

  const KGposeConfig& config() const { return cfg_; }

  // Children (state_dict prefixes in quotes).
  std::shared_ptr<RgbBranch> cnn;                    // "cnn."
  std::shared_ptr<RandlaNet> rndla;                  // "rndla."
  std::shared_ptr<ModuleList> ds_fusion, up_fusion;  // "ds_fusion.<i>.", "up_fusion.<j>." (FusionStage)
  std::shared_ptr<ModuleList> ds_short,
      up_short;                           // "ds_short.<i-1>." (i = 1..3), "up_short.<j>." (PointAttention)
  std::shared_ptr<ModuleList> up_long;    // "up_long.<j>." (PointAttention)
  std::shared_ptr<Conv1d> final_conv;     // "final_conv." (rndla dec ⊕ rgb at choose -> final rgbd)
  std::shared_ptr<BatchNorm1d> final_bn;  // "final_bn."
  std::shared_ptr<PointAttention> final_short;   // "final_short." (final <- last decoder stage)
  std::shared_ptr<PointHead> seg_head, kp_head;  // "seg_head.", "kp_head."
  // The paper's pose branch: null when object_translation (the object encoder then gives R and t).
  std::shared_ptr<KeypointGraphEmbedding> kp_graph;   // "kp_graph."
  std::shared_ptr<LocalGraphEmbedding> local_graph;   // "local_graph."
  std::shared_ptr<PointHead> rot_head, trans_head;    // "rot_head." (null with object_encoder), "trans_head."
  std::shared_ptr<ObjectPoseEncoder> object_encoder;  // "object_encoder." (null unless configured)
  std::shared_ptr<PointHead> pixel_seg_head;          // "pixel_seg_head." (null unless configured)

 private:
  KGposeConfig cfg_;
  Tensor model_keypoints_;
};

}  // namespace kg::nn::kgpose
