#include "nn/kgpose/object_encoder.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <string>
#include <vector>

#include <Eigen/Geometry>

#include "core/autograd/grad_mode.h"
#include "core/check.h"
#include "core/ops.h"
#include "nn/kgpose/heads.h"
#include "nn/kgpose/segment_pool.h"

namespace kg::nn::kgpose {
namespace {

/// 1x1 conv with bias -> Mish.
class ConvMish : public UnaryModule {
 public:
  ConvMish(int64_t in, int64_t out, Generator& gen) {
    conv = register_module("conv", std::make_shared<Conv1d>(Conv1d::Options{in, out, 1, true}, gen));
  }
  Tensor forward(const Tensor& x) const override { return mish(conv->forward(x)); }
  std::shared_ptr<Conv1d> conv;
};

std::shared_ptr<Sequential> mlp(int64_t in, const std::vector<int64_t>& widths, int64_t out, Generator& gen) {
  auto s = std::make_shared<Sequential>();
  int64_t c = in;
  for (int64_t w : widths) {
    s->push_back(std::make_shared<ConvMish>(c, w, gen));
    c = w;
  }
  if (out > 0) s->push_back(std::make_shared<Conv1d>(Conv1d::Options{c, out, 1, true}, gen));
  return s;
}

// Per point, the in-plane augmentation's rotation A (row-major 3x3): a turn by an angle hashed from the
// segment's mean point about the unit ray through it; identity for background points. centre: (B, 3, N)
// contiguous, each point's segment mean (0 for background).
std::vector<float> inplane_rotations(const Tensor& centre, const Tensor& labels) {
  const int64_t B = centre.size(0), N = centre.size(2);
  const float* c = centre.data<float>();
  const Tensor lab_c = labels.contiguous();
  const int64_t* lab = lab_c.data<int64_t>();
  std::vector<float> A(static_cast<size_t>(B * N * 9), 0.f);
  for (int64_t b = 0; b < B; ++b)
    for (int64_t n = 0; n < N; ++n) {
      float* a = A.data() + (b * N + n) * 9;
      const double x = c[(b * 3 + 0) * N + n], y = c[(b * 3 + 1) * N + n], z = c[(b * 3 + 2) * N + n];
      const double len = std::sqrt(x * x + y * y + z * z);
      if (lab[b * N + n] == 0 || len < 1e-9) {
        a[0] = a[4] = a[8] = 1.f;
        continue;
      }
      // splitmix-style mixing of the sample index and the bits of the segment's mean point.
      uint64_t h = 0x9e3779b97f4a7c15ull ^ static_cast<uint64_t>(b);
      for (int k = 0; k < 3; ++k) {
        uint32_t bits;
        std::memcpy(&bits, c + (b * 3 + k) * N + n, sizeof(bits));
        h = (h ^ bits) * 0xbf58476d1ce4e5b9ull;
        h ^= h >> 31;
      }
      const double angle = static_cast<double>(h >> 11) * (2.0 * M_PI / 9007199254740992.0);
      const Eigen::Matrix3d R = Eigen::AngleAxisd(angle, Eigen::Vector3d(x, y, z) / len).toRotationMatrix();
      for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) a[i * 3 + j] = static_cast<float>(R(i, j));
    }
  return A;
}

// v: (B, 3, N) -> A_n v_n per point n, with A as from inplane_rotations.
Tensor rotate_columns(const Tensor& v, const std::vector<float>& A) {
  const Tensor src = v.contiguous();
  const int64_t B = src.size(0), N = src.size(2);
  std::vector<float> out(static_cast<size_t>(B * 3 * N));
  const float* s = src.data<float>();
  for (int64_t b = 0; b < B; ++b)
    for (int64_t n = 0; n < N; ++n) {
      const float* a = A.data() + (b * N + n) * 9;
      for (int i = 0; i < 3; ++i) {
        float acc = 0;
        for (int k = 0; k < 3; ++k) acc += a[i * 3 + k] * s[(b * 3 + k) * N + n];
        out[static_cast<size_t>((b * 3 + i) * N + n)] = acc;
      }
    }
  return from_vector<float>(out, {B, 3, N});
}

// The inlier labels of each segment (outliers -> 0) and, for every point, a point of its segment that is an
// inlier (itself when it is one), so that the segment's output reaches all its points. xyz: (B, 3, N)
// contiguous f32.
struct Inliers {
  Tensor labels;  // (B, N) i64
  Tensor source;  // (B, N) i64
};
Inliers segment_inliers(const Tensor& xyz, const Tensor& labels, int64_t C, double factor) {
  const int64_t B = xyz.size(0), N = xyz.size(2);
  const float* p = xyz.data<float>();
  const Tensor lab_c = labels.contiguous();
  const int64_t* lab = lab_c.data<int64_t>();
  std::vector<int64_t> out(lab, lab + B * N), src(static_cast<size_t>(B * N));
  for (int64_t b = 0; b < B; ++b) {
    std::vector<std::vector<int64_t>> members(static_cast<size_t>(C));
    for (int64_t n = 0; n < N; ++n) {
      src[static_cast<size_t>(b * N + n)] = n;
      if (lab[b * N + n] > 0) members[static_cast<size_t>(lab[b * N + n])].push_back(n);
    }
    for (const std::vector<int64_t>& m : members) {
      if (m.size() < 4) continue;
      auto median_of = [](std::vector<double> v) {
        std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2), v.end());
        return v[v.size() / 2];
      };
      double med[3];
      for (int k = 0; k < 3; ++k) {
        std::vector<double> v;
        for (int64_t n : m) v.push_back(p[(b * 3 + k) * N + n]);
        med[k] = median_of(v);
      }
      std::vector<double> dist;
      for (int64_t n : m) {
        double d2 = 0;
        for (int k = 0; k < 3; ++k) d2 += std::pow(p[(b * 3 + k) * N + n] - med[k], 2);
        dist.push_back(std::sqrt(d2));
      }
      const double limit = factor * median_of(dist);
      int64_t keep = -1;
      for (size_t i = 0; i < m.size(); ++i)
        if (dist[i] <= limit) keep = m[i];
      for (size_t i = 0; i < m.size(); ++i)
        if (dist[i] > limit) {
          out[static_cast<size_t>(b * N + m[i])] = 0;
          src[static_cast<size_t>(b * N + m[i])] = keep;  // at least half the segment is within the limit
        }
    }
  }
  return {from_vector<int64_t>(out, {B, N}), from_vector<int64_t>(src, {B, N})};
}

// The distinct labels of each sample in order of first occurrence: rep (B, S) the first point of each (padded
// with the sample's first), slot (B, N) the position of each point's label in that list.
struct Groups {
  Tensor rep, slot;
};
Groups label_groups(const Tensor& labels) {
  const Tensor lab_c = labels.contiguous();
  const int64_t B = labels.size(0), N = labels.size(1);
  const int64_t* lab = lab_c.data<int64_t>();
  std::vector<std::vector<int64_t>> reps(static_cast<size_t>(B));
  std::vector<int64_t> slot(static_cast<size_t>(B * N));
  size_t S = 1;
  for (int64_t b = 0; b < B; ++b) {
    std::vector<int64_t> seen;  // labels in order of first occurrence
    for (int64_t n = 0; n < N; ++n) {
      const int64_t l = lab[b * N + n];
      size_t k = 0;
      while (k < seen.size() && seen[k] != l) ++k;
      if (k == seen.size()) {
        seen.push_back(l);
        reps[static_cast<size_t>(b)].push_back(n);
      }
      slot[static_cast<size_t>(b * N + n)] = static_cast<int64_t>(k);
    }
    S = std::max(S, reps[static_cast<size_t>(b)].size());
  }
  std::vector<int64_t> rep(static_cast<size_t>(B) * S, 0);
  for (int64_t b = 0; b < B; ++b)
    for (size_t k = 0; k < S; ++k) {
      const std::vector<int64_t>& r = reps[static_cast<size_t>(b)];
      rep[static_cast<size_t>(b) * S + k] = k < r.size() ? r[k] : (r.empty() ? 0 : r[0]);
    }
  return {from_vector<int64_t>(rep, {B, static_cast<int64_t>(S)}), from_vector<int64_t>(slot, {B, N})};
}

}  // namespace

ObjectPoseEncoder::ObjectPoseEncoder(const Options& opt, Generator& gen) : opt_(opt) {
  KG_CHECK(!opt.widths.empty(), "ObjectPoseEncoder: widths must not be empty");
  KG_CHECK(opt.num_classes >= 2, "ObjectPoseEncoder: num_classes must be >= 2, got ", opt.num_classes);
  for (int64_t w : opt.widths) KG_CHECK(w >= 1, "ObjectPoseEncoder: every width must be >= 1, got ", w);
  for (int64_t w : opt.hidden)
    KG_CHECK(w >= 1, "ObjectPoseEncoder: every hidden width must be >= 1, got ", w);
  point_mlp = register_module("point_mlp", mlp(opt.normals ? 9 : 6, opt.widths, 0, gen));
  head = register_module("head",
                         mlp(opt.widths.back() + opt.num_classes, opt.hidden, opt.translation ? 9 : 6, gen));
}

ObjectPoseEncoder::Output ObjectPoseEncoder::forward(const Tensor& points, const Tensor& labels) const {
  KG_CHECK(points.defined() && points.dim() == 3 && points.size(2) >= kObjectEncoderInputs,
           "ObjectPoseEncoder: expected points (B, N, >= ", kObjectEncoderInputs, "), got ",
           points.defined() ? shape_str(points.shape()) : std::string("undefined"));
  KG_CHECK(labels.defined() && labels.dim() == 2 && labels.dtype() == DType::i64 &&
               labels.size(0) == points.size(0) && labels.size(1) == points.size(1),
           "ObjectPoseEncoder: expected labels (", points.size(0), ", ", points.size(1), ") i64, got ",
           labels.defined() ? shape_str(labels.shape()) : std::string("undefined"));
  const int64_t C = opt_.num_classes;
  const bool augment = opt_.inplane_augment && is_training();
  Tensor input, centre, cls, At;  // At: (B, N, 3, 3) the augmentation's A^T per point
  Tensor inlier_labels = labels,
         source;  // source: (B, N) an inlier of each point's segment (outlier_factor > 0)
  {
    NoGradGuard ng;  // the inputs are constants
    const Tensor p = points.narrow(2, 0, kObjectEncoderInputs).to(DType::f32).permute({0, 2, 1}).contiguous();
    const Tensor xyz = p.narrow(1, 0, 3);  // (B, 3, N)
    if (opt_.outlier_factor > 0 && !is_training()) {
      const Inliers in = segment_inliers(xyz.contiguous(), labels, C, opt_.outlier_factor);
      inlier_labels = in.labels;
      source = in.source;
    }
    centre =
        segment_pool(xyz, inlier_labels, C, false).narrow(1, 3, 3).contiguous();  // means; 0 for background
    Tensor offsets = sub(xyz, centre), normals = p.narrow(1, 6, 3);
    if (augment) {
      const std::vector<float> A = inplane_rotations(centre, inlier_labels);
      offsets = rotate_columns(offsets, A);
      normals = rotate_columns(normals, A);
      At = from_vector<float>(A, {points.size(0), points.size(1), 3, 3}).transpose(2, 3);
    }
    input = opt_.normals ? cat({mul(offsets, 10.0), sub(p.narrow(1, 3, 3), 0.5), normals}, 1)
                         : cat({mul(offsets, 10.0), sub(p.narrow(1, 3, 3), 0.5)}, 1);
    cls = one_hot(labels, C, DType::f32).permute({0, 2, 1}).contiguous();  // (B, C, N)
  }
  const Tensor h = point_mlp->forward(input);  // (B, W, N)
  const int64_t W = h.size(1);
  Tensor pooled = segment_pool(h, inlier_labels, C, false).narrow(1, 2 * W, W);  // the segment's max
  if (source.defined()) {
    // The outliers take their segment's feature (and, below, its centre) from one of its inliers.
    pooled = gather_points(pooled, source);
    NoGradGuard ng;
    centre = gather_points(centre, source).contiguous();
    if (augment)
      At = gather_points(At.reshape({At.size(0), At.size(1), 9}).permute({0, 2, 1}), source)
               .permute({0, 2, 1})
               .reshape(At.shape());
  }
  // Every point of a segment (and every background point) has the same pooled feature and class, so the head
  // runs once per segment, on a representative point of it, and its output is gathered back to the points.
  const Groups g = label_groups(labels);
  const Tensor o =
      gather_points(head->forward(cat({gather_points(pooled, g.rep), gather_points(cls, g.rep)}, 1)), g.slot);
  Output out;
  out.R = rotations_from_head(o.narrow(1, 0, 6));  // (B, N, 3, 3), of the (turned) input
  // Turned back: R = A^T R', as the sum over k of A^T[i][k] R'[k][j].
  if (augment) out.R = sum(mul(At.unsqueeze(4), out.R.unsqueeze(2)), {3});
  if (opt_.translation) {
    Tensor offset = mul(o.narrow(1, 6, 3), 0.1).permute({0, 2, 1});  // (B, N, 3) m: regressed in decimetres
    if (augment) offset = sum(mul(At, offset.unsqueeze(2)), {3});    // A^T offset
    out.t = add(centre.permute({0, 2, 1}), offset);
  }
  return out;
}

}  // namespace kg::nn::kgpose
