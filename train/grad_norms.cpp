#include "train/grad_norms.h"

#include <cmath>
#include <utility>

#include "core/ops.h"

namespace kg::train {

std::string parameter_group(const std::string& name) {
  const std::string top = name.substr(0, name.find('.'));
  if (top == "cnn") return "rgb";
  if (top == "rndla") return "points";
  if (top == "seg_head" || top == "kp_head") return top;
  if (top == "kp_graph" || top == "local_graph" || top == "rot_head" || top == "trans_head" ||
      top == "object_encoder")
    return "pose_branch";
  return "fusion";
}

std::map<std::string, std::map<std::string, double>> term_gradient_norms(
    const LossTerms& terms, const LossWeights& w, const std::vector<NamedParameter>& params) {
  const std::vector<std::pair<std::string, std::pair<Tensor, double>>> weighted = {
      {"seg", {terms.seg, w.alpha}},
      {"kp", {terms.kp, w.beta}},
      {"geom", {terms.geom, w.gamma}},
      {"rot", {terms.rot, w.delta}},
      {"t", {terms.t, w.delta * w.mu}}};
  auto clear = [&] {
    for (const auto& np : params) {
      Tensor p = np.second;
      p.zero_grad();
    }
  };
  std::map<std::string, std::map<std::string, double>> out;
  for (const auto& [term, tw] : weighted) {
    const auto& [value, weight] = tw;
    if (!value.defined() || !value.requires_grad()) continue;
    clear();
    mul(value, weight).backward(Tensor(), /*retain_graph=*/true);
    std::map<std::string, double> sq;
    for (const auto& [name, p] : params) {
      const Tensor g = p.grad();
      if (!g.defined()) continue;
      const Tensor gc = g.contiguous();
      const float* d = gc.data<float>();
      double s = 0;
      for (int64_t i = 0, n = gc.numel(); i < n; ++i) s += static_cast<double>(d[i]) * d[i];
      const std::string group = parameter_group(name);
      sq[group] += s;
      if (group == "rgb" || group == "points" || group == "fusion") sq["trunk"] += s;
    }
    for (const auto& [group, s] : sq) out[term][group] = std::sqrt(s);
  }
  clear();
  return out;
}

}  // namespace kg::train
