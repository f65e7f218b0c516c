// KGpose losses (see losses.h): composites of core ops, so autograd provides every gradient.
#include "train/losses.h"

#include <cmath>
#include <limits>
#include <optional>

#include "core/autograd/grad_mode.h"
#include "core/ops.h"
#include "model/config.h"

namespace kg::train {

namespace {

void check_labels(const char* op, const Tensor& labels, int64_t B, int64_t N) {
  KG_CHECK(labels.dtype() == DType::i64, op, ": labels must be i64, got ", dtype_name(labels.dtype()));
  KG_CHECK(labels.dim() == 2 && labels.size(0) == B && labels.size(1) == N, op, ": labels must be (", B, ", ",
           N, "), got ", shape_str(labels.shape()));
}

void check_float(const char* op, const char* arg, const Tensor& t, DType dt) {
  KG_CHECK(t.defined(), op, ": ", arg, " is undefined");
  KG_CHECK(t.dtype() == DType::f32 || t.dtype() == DType::f64, op, ": ", arg, " must be f32 or f64, got ",
           dtype_name(t.dtype()));
  KG_CHECK(t.dtype() == dt, op, ": ", arg, " is ", dtype_name(t.dtype()), ", expected ", dtype_name(dt));
}

// Foreground mask (B, N) in dtype dt and per-sample 1 / (count + 1e-3) (B); constants for autograd.
std::pair<Tensor, Tensor> foreground(const Tensor& labels, DType dt) {
  const Tensor l = labels.contiguous();
  const int64_t B = l.size(0), N = l.size(1);
  const int64_t* lp = l.data<int64_t>();
  std::vector<double> mask(B * N), inv(B);
  for (int64_t b = 0; b < B; ++b) {
    int64_t c = 0;
    for (int64_t n = 0; n < N; ++n) {
      const bool fg = lp[b * N + n] > 0;
      mask[b * N + n] = fg ? 1.0 : 0.0;
      c += fg;
    }
    inv[b] = 1.0 / (static_cast<double>(c) + 1e-3);
  }
  return {from_vector<double>(mask, {B, N}).to(dt), from_vector<double>(inv, {B}).to(dt)};
}

void check_offsets(const char* op, const Tensor& pred, const Tensor& target, const Tensor& labels) {
  check_float(op, "pred", pred, pred.defined() ? pred.dtype() : DType::f32);
  check_float(op, "target", target, pred.dtype());
  KG_CHECK(pred.dim() == 4 && pred.size(3) == 3, op, ": pred must be (B, K, N, 3), got ",
           shape_str(pred.shape()));
  KG_CHECK(target.shape() == pred.shape(), op, ": target must match pred ", shape_str(pred.shape()), ", got ",
           shape_str(target.shape()));
  check_labels(op, labels, pred.size(0), pred.size(2));
}

void check_rotations(const char* op, const Tensor& R_pred, const Tensor& R_gt, const Tensor& pts) {
  check_float(op, "R_pred", R_pred, R_pred.defined() ? R_pred.dtype() : DType::f32);
  check_float(op, "R_gt", R_gt, R_pred.dtype());
  check_float(op, "points", pts, R_pred.dtype());
  KG_CHECK(R_pred.dim() == 3 && R_pred.size(1) == 3 && R_pred.size(2) == 3, op,
           ": R_pred must be (O, 3, 3), got ", shape_str(R_pred.shape()));
  KG_CHECK(R_gt.shape() == R_pred.shape(), op, ": R_gt must be ", shape_str(R_pred.shape()), ", got ",
           shape_str(R_gt.shape()));
  KG_CHECK(pts.dim() == 3 && pts.size(0) == R_pred.size(0) && pts.size(2) == 3 && pts.size(1) >= 1, op,
           ": points must be (", R_pred.size(0), ", P >= 1, 3), got ", shape_str(pts.shape()));
}

}  // namespace

Tensor focal_loss(const Tensor& logits, const Tensor& labels, double gamma, bool detach_weight,
                  double class_balance) {
  check_float("focal_loss", "logits", logits, logits.defined() ? logits.dtype() : DType::f32);
  KG_CHECK(logits.dim() == 3, "focal_loss: logits must be (B, C, N), got ", shape_str(logits.shape()));
  const int64_t B = logits.size(0), C = logits.size(1), N = logits.size(2);
  check_labels("focal_loss", labels, B, N);
  KG_CHECK(gamma >= 0, "focal_loss: gamma must be >= 0, got ", gamma);
  KG_CHECK(class_balance >= 0, "focal_loss: class_balance must be >= 0, got ", class_balance);
  const std::vector<int64_t> lv = labels.to_vector<int64_t>();
  for (size_t i = 0; i < lv.size(); ++i)
    KG_CHECK(lv[i] >= 0 && lv[i] < C, "focal_loss: label ", lv[i], " at (", i / N, ", ", i % N,
             ") is outside [0, ", C, ")");
  const Tensor logp = log_softmax(logits, 1);                           // (B, C, N)
  const Tensor lp = gather(logp, 1, labels.contiguous().unsqueeze(1));  // (B, 1, N)
  Tensor weight = pow(rsub(1.0, exp(lp)), gamma);
  if (detach_weight) weight = weight.detach();
  if (class_balance > 0) {
    std::vector<double> count(C, 0.0);
    for (int64_t l : lv) count[l] += 1;
    std::vector<double> wv(lv.size());
    double total = 0;
    for (size_t i = 0; i < lv.size(); ++i) total += wv[i] = std::pow(count[lv[i]], -class_balance);
    const double scale = static_cast<double>(lv.size()) / total;
    for (double& x : wv) x *= scale;
    weight = mul(weight, from_vector<double>(wv, {B, 1, N}).to(logits.dtype()));
  }
  return neg(mean(mul(weight, lp)));
}

Tensor keypoint_offset_loss(const Tensor& pred, const Tensor& target, const Tensor& labels) {
  check_offsets("keypoint_offset_loss", pred, target, labels);
  const int64_t B = pred.size(0), N = pred.size(2);
  auto [mask, inv] = foreground(labels, pred.dtype());
  const Tensor per_sample = sum(mul(abs(sub(pred, target)), mask.view({B, 1, N, 1})), {1, 2, 3});  // (B)
  return sum(mul(per_sample, inv));
}

Tensor keypoint_geometry_loss(const Tensor& pred, const Tensor& target, const Tensor& labels) {
  check_offsets("keypoint_geometry_loss", pred, target, labels);
  const int64_t B = pred.size(0), K = pred.size(1), N = pred.size(2);
  KG_CHECK(K >= 2, "keypoint_geometry_loss: needs at least 2 keypoints, got ", K);
  // Only foreground points contribute: gather them first (flat index b * N + n), with their sample's weight
  // 1 / (n_fg(b) + 1e-3). This is the heaviest term (K(K-1)/2 pairs per point), so skipping the background
  // saves most of its time and memory.
  const std::vector<int64_t> lv = labels.to_vector<int64_t>();
  std::vector<int64_t> fg;
  std::vector<double> count(B, 0.0);
  for (int64_t i = 0; i < B * N; ++i)
    if (lv[i] > 0) fg.push_back(i), count[i / N] += 1;
  if (fg.empty()) return mul(sum(pred), 0.0);  // keeps the graph (zero gradient)
  const int64_t F = static_cast<int64_t>(fg.size());
  std::vector<double> wv(F);
  for (int64_t f = 0; f < F; ++f) wv[f] = 1.0 / (count[fg[f] / N] + 1e-3);
  const Tensor idx = from_vector<int64_t>(fg, {F});
  const Tensor w = from_vector<double>(wv, {F, 1}).to(pred.dtype());
  auto points = [&](const Tensor& t) {  // (B, K, N, 3) -> (F, K, 3)
    return index_select(t.permute({0, 2, 1, 3}).reshape({B * N, K, 3}), 0, idx);
  };
  const Tensor pf = points(pred), tf = points(target);
  std::vector<int64_t> ii, jj;
  for (int64_t i = 0; i < K; ++i)
    for (int64_t j = i + 1; j < K; ++j) ii.push_back(i), jj.push_back(j);
  const int64_t P = static_cast<int64_t>(ii.size());
  const Tensor I = from_vector<int64_t>(ii, {P}), J = from_vector<int64_t>(jj, {P});
  // kp_i - kp_j = offset_j - offset_i.
  const Tensor dp = sub(index_select(pf, 1, J), index_select(pf, 1, I));  // (F, P, 3)
  const Tensor dt = sub(index_select(tf, 1, J), index_select(tf, 1, I));  // (F, P, 3)
  constexpr double kEps = 1e-8;
  const double inf = std::numeric_limits<double>::infinity();
  const Tensor denom = mul(clamp(norm(dp, {2}), kEps, inf), clamp(norm(dt, {2}), kEps, inf));
  const Tensor cosv = div(sum(mul(dp, dt), {2}), denom);  // (F, P)
  return sum(mul(rsub(1.0, cosv), w));
}

Tensor translation_loss(const Tensor& pred, const Tensor& target, const Tensor& labels) {
  check_float("translation_loss", "pred", pred, pred.defined() ? pred.dtype() : DType::f32);
  check_float("translation_loss", "target", target, pred.dtype());
  KG_CHECK(pred.dim() == 3 && pred.size(2) == 3, "translation_loss: pred must be (B, N, 3), got ",
           shape_str(pred.shape()));
  KG_CHECK(target.shape() == pred.shape(), "translation_loss: target must match pred ",
           shape_str(pred.shape()), ", got ", shape_str(target.shape()));
  const int64_t B = pred.size(0), N = pred.size(1);
  check_labels("translation_loss", labels, B, N);
  auto [mask, inv] = foreground(labels, pred.dtype());
  const Tensor per_sample = sum(mul(abs(sub(pred, target)), mask.view({B, N, 1})), {1, 2});
  return sum(mul(per_sample, inv));
}

Tensor add_rotation_distance(const Tensor& R_pred, const Tensor& R_gt, const Tensor& pts) {
  check_rotations("add_rotation_distance", R_pred, R_gt, pts);
  const Tensor a = matmul(pts, R_pred.transpose(1, 2));  // (O, P, 3): rows R m_p
  const Tensor b = matmul(pts, R_gt.transpose(1, 2));
  return mean(norm(sub(a, b), {2}), {1});
}

Tensor adds_rotation_distance(const Tensor& R_pred, const Tensor& R_gt, const Tensor& pts) {
  check_rotations("adds_rotation_distance", R_pred, R_gt, pts);
  const Tensor pr = matmul(pts, R_pred.transpose(1, 2));              // (O, P, 3)
  const Tensor gt = matmul(pts, R_gt.transpose(1, 2));                // (O, P, 3)
  const Tensor d = norm(sub(gt.unsqueeze(2), pr.unsqueeze(1)), {3});  // (O, P_gt, P_pred)
  return mean(min(d, 2).values, {1});
}

Tensor rotation_loss(const Tensor& R_pred, const Tensor& R_gt, const Tensor& pts,
                     const std::vector<bool>& symmetric) {
  check_rotations("rotation_loss", R_pred, R_gt, pts);
  const int64_t O = R_pred.size(0);
  KG_CHECK(static_cast<int64_t>(symmetric.size()) == O, "rotation_loss: ", symmetric.size(),
           " symmetric flags for ", O, " objects");
  if (O == 0) return mul(sum(R_pred), 0.0);  // keeps the graph (zero gradient)
  std::vector<int64_t> sym, asym;
  for (int64_t o = 0; o < O; ++o) (symmetric[o] ? sym : asym).push_back(o);
  Tensor total;
  auto accumulate = [&](const std::vector<int64_t>& idx, bool s) {
    if (idx.empty()) return;
    const Tensor I = from_vector<int64_t>(idx, {static_cast<int64_t>(idx.size())});
    const Tensor rp = index_select(R_pred, 0, I), rg = index_select(R_gt, 0, I), p = index_select(pts, 0, I);
    const Tensor part = sum(s ? adds_rotation_distance(rp, rg, p) : add_rotation_distance(rp, rg, p));
    total = total.defined() ? add(total, part) : part;
  };
  accumulate(asym, false);
  accumulate(sym, true);
  return div(total, static_cast<double>(O));
}

std::vector<bool> symmetric_flags(const Tensor& cls_ids, const std::vector<int64_t>& symmetric_ids) {
  KG_CHECK(cls_ids.dtype() == DType::i64 && cls_ids.dim() == 1,
           "symmetric_flags: cls_ids must be (O) i64, got ", dtype_name(cls_ids.dtype()), " ",
           shape_str(cls_ids.shape()));
  std::vector<bool> out;
  for (int64_t c : cls_ids.to_vector<int64_t>())
    out.push_back(std::find(symmetric_ids.begin(), symmetric_ids.end(), c) != symmetric_ids.end());
  return out;
}

LossWeights loss_weights(const model::TrainConfig& t, int64_t epoch) {
  LossWeights w;
  w.alpha = t.alpha;
  w.beta = t.beta;
  w.gamma = t.gamma;
  w.mu = t.mu;
  w.delta = model::loss_delta(t, epoch);
  w.focal_gamma = t.focal_gamma;
  w.focal_detach_weight = t.focal_detach_weight;
  w.seg_class_balance = t.seg_class_balance;
  return w;
}

LossTerms compute_losses(const LossInputs& in, const LossWeights& w) {
  LossTerms r;
  r.seg = focal_loss(in.seg_logits, in.labels, w.focal_gamma, w.focal_detach_weight, w.seg_class_balance);
  {
    // A term of weight 0 is still computed for the log, without a graph: its backward would only add zeros
    // (the keypoint-geometry loss's and the pose branch's are the costliest).
    std::optional<NoGradGuard> off;
    if (w.beta == 0) off.emplace();
    r.kp = keypoint_offset_loss(in.kp_offsets_pred, in.kp_offsets_target, in.labels);
    off.reset();
    if (w.gamma == 0) off.emplace();
    r.geom = keypoint_geometry_loss(in.kp_offsets_pred, in.kp_offsets_target, in.labels);
    off.reset();
    if (w.delta == 0) off.emplace();  // likewise the pose term (rot + mu t)
    r.t = translation_loss(in.t_pred, in.t_target, in.labels);
    r.rot = rotation_loss(in.R_pred, in.R_gt, in.model_points, in.symmetric);
  }
  r.total = add(add(add(mul(r.seg, w.alpha), mul(r.kp, w.beta)), mul(r.geom, w.gamma)),
                mul(add(r.rot, mul(r.t, w.mu)), w.delta));
  return r;
}

std::map<std::string, double> LossTerms::values() const {
  return {{"seg", seg.item()}, {"kp", kp.item()},   {"geom", geom.item()},
          {"t", t.item()},     {"rot", rot.item()}, {"total", total.item()}};
}

std::string LossTerms::first_non_finite() const {
  const std::pair<const char*, const Tensor*> terms[] = {{"seg", &seg}, {"kp", &kp},   {"geom", &geom},
                                                         {"t", &t},     {"rot", &rot}, {"total", &total}};
  for (const auto& [name, tp] : terms)
    if (tp->defined() && !std::isfinite(tp->item())) return name;
  return "";
}

}  // namespace kg::train
