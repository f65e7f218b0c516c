// AdamW (see adamw.h for the update) and the Optimizer base.
#include "train/adamw.h"

#include <cctype>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <set>
#include <sstream>

#include "core/autograd/grad_mode.h"
#include "core/parallel.h"

namespace kg::train {

namespace {

std::string fmt_double(double v) {
  char buf[40];
  std::snprintf(buf, sizeof buf, "%.17g", v);
  return buf;
}

std::string lower(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

std::vector<std::string> split_dots(const std::string& name) {
  std::vector<std::string> parts;
  std::string cur;
  for (char c : name) {
    if (c == '.') {
      parts.push_back(cur);
      cur.clear();
    } else {
      cur += c;
    }
  }
  parts.push_back(cur);
  return parts;
}

const std::string& meta_get(const MetadataMap& m, const std::string& key) {
  auto it = m.find(key);
  KG_CHECK(it != m.end(), "optimizer state: missing metadata key '", key, "'");
  return it->second;
}

double meta_double(const MetadataMap& m, const std::string& key) {
  const std::string& s = meta_get(m, key);
  char* end = nullptr;
  const double v = std::strtod(s.c_str(), &end);
  KG_CHECK(!s.empty() && end == s.c_str() + s.size(), "optimizer state: '", key, "' is not a number: '", s,
           "'");
  return v;
}

int64_t meta_int(const MetadataMap& m, const std::string& key) {
  const std::string& s = meta_get(m, key);
  char* end = nullptr;
  const long long v = std::strtoll(s.c_str(), &end, 10);
  KG_CHECK(!s.empty() && end == s.c_str() + s.size(), "optimizer state: '", key, "' is not an integer: '", s,
           "'");
  return v;
}

// Scalars of one update in the parameter's dtype.
template <class T>
struct AdamWScalars {
  T decay, b1, one_minus_b1, b2, one_minus_b2, bc2_sqrt, eps, neg_step_size;
};

// The fused loop over [b, e): plain pointers and by-value scalars so the compiler can vectorise it.
template <class T>
void adamw_range(T* __restrict p, const T* __restrict g, T* __restrict m, T* __restrict v, int64_t b,
                 int64_t e, const AdamWScalars<T> k) {
  for (int64_t i = b; i < e; ++i) {
    const T gi = g[i];
    const T pi = p[i] * k.decay;
    const T mi = m[i] * k.b1 + k.one_minus_b1 * gi;
    const T vi = v[i] * k.b2 + k.one_minus_b2 * gi * gi;
    m[i] = mi;
    v[i] = vi;
    const T denom = std::sqrt(vi) / k.bc2_sqrt + k.eps;
    p[i] = pi + k.neg_step_size * mi / denom;
  }
}

template <class T>
void adamw_update(T* p, const T* g, T* m, T* v, int64_t n, double lr, double wd, double beta1, double beta2,
                  double eps, int64_t step) {
  // Scalars as torch computes them in Python (double), then used in the tensor's dtype like torch's
  // mul_/add_/addcmul_/addcdiv_ with a Python scalar.
  const double bias_correction1 = 1.0 - std::pow(beta1, static_cast<double>(step));
  const double bias_correction2 = 1.0 - std::pow(beta2, static_cast<double>(step));
  const AdamWScalars<T> k{static_cast<T>(1.0 - lr * wd), static_cast<T>(beta1),
                          static_cast<T>(1.0 - beta1),   static_cast<T>(beta2),
                          static_cast<T>(1.0 - beta2),   static_cast<T>(std::sqrt(bias_correction2)),
                          static_cast<T>(eps),           static_cast<T>(-(lr / bias_correction1))};
  parallel_for(0, n, 16384, [=](int64_t b, int64_t e) { adamw_range<T>(p, g, m, v, b, e, k); });
}

}  // namespace

// ---- Optimizer ----

Optimizer::Optimizer(std::vector<ParamGroup> groups) : groups_(std::move(groups)) {
  std::set<std::string> seen;
  for (const ParamGroup& g : groups_) {
    for (const auto& [name, p] : g.params) {
      KG_CHECK(seen.insert(name).second, "optimizer: parameter '", name, "' appears twice");
      KG_CHECK(p.defined(), "optimizer: parameter '", name, "' is undefined");
      KG_CHECK(p.is_leaf(), "optimizer: parameter '", name, "' is not a leaf tensor");
      KG_CHECK(p.dtype() == DType::f32 || p.dtype() == DType::f64, "optimizer: parameter '", name,
               "' must be f32 or f64, got ", dtype_name(p.dtype()));
      KG_CHECK(p.is_contiguous(), "optimizer: parameter '", name, "' must be contiguous");
    }
  }
}

void Optimizer::zero_grad() {
  for (ParamGroup& g : groups_)
    for (auto& np : g.params) np.second.zero_grad();
}

// ---- the no-decay rule ----

bool is_no_decay_parameter(const std::string& name, const Tensor& param) {
  if (param.dim() <= 1) return true;
  const std::vector<std::string> parts = split_dots(name);
  if (lower(parts.back()) == "bias") return true;
  for (size_t i = 0; i + 1 < parts.size(); ++i) {
    const std::string c = lower(parts[i]);
    if (c.rfind("bn", 0) == 0 || c.rfind("norm", 0) == 0) return true;
    // "...norm" or "...norm<digits>" (layernorm, batch_norm, norm2), not words like "abnormal".
    size_t end = c.size();
    while (end > 0 && std::isdigit(static_cast<unsigned char>(c[end - 1]))) --end;
    if (end >= 4 && c.compare(end - 4, 4, "norm") == 0) return true;
  }
  return false;
}

std::vector<ParamGroup> make_param_groups(const std::vector<NamedParameter>& params, const AdamWOptions& opt,
                                          bool apply_rule) {
  ParamGroup decay{"decay", {}, opt.lr, opt.weight_decay, opt.beta1, opt.beta2, opt.eps};
  ParamGroup no_decay{"no_decay", {}, opt.lr, 0.0, opt.beta1, opt.beta2, opt.eps};
  for (const NamedParameter& np : params) {
    KG_CHECK(np.second.defined(), "make_param_groups: parameter '", np.first, "' is undefined");
    if (apply_rule && is_no_decay_parameter(np.first, np.second))
      no_decay.params.push_back(np);
    else
      decay.params.push_back(np);
  }
  return {std::move(decay), std::move(no_decay)};
}

// ---- AdamW ----

AdamW::AdamW(std::vector<ParamGroup> groups) : Optimizer(std::move(groups)) {
  for (size_t i = 0; i < groups_.size(); ++i) {
    const ParamGroup& g = groups_[i];
    KG_CHECK(g.lr >= 0 && g.weight_decay >= 0 && g.eps >= 0, "AdamW: group ", i, " ('", g.name,
             "'): lr, weight_decay and eps must be >= 0 (got ", g.lr, ", ", g.weight_decay, ", ", g.eps, ")");
    KG_CHECK(g.beta1 >= 0 && g.beta1 < 1 && g.beta2 >= 0 && g.beta2 < 1, "AdamW: group ", i, " ('", g.name,
             "'): betas must be in [0, 1) (got ", g.beta1, ", ", g.beta2, ")");
  }
}

AdamW::AdamW(const std::vector<NamedParameter>& params, const AdamWOptions& opt)
    : AdamW(make_param_groups(params, opt)) {}

void AdamW::step() {
  NoGradGuard no_grad;
  for (const ParamGroup& g : groups_) {
    for (const auto& [name, p] : g.params) {
      const Tensor grad_raw = p.grad();
      if (!grad_raw.defined()) continue;
      KG_CHECK(grad_raw.shape() == p.shape() && grad_raw.dtype() == p.dtype(), "AdamW: gradient of '", name,
               "' is ", dtype_name(grad_raw.dtype()), " ", shape_str(grad_raw.shape()), ", parameter is ",
               dtype_name(p.dtype()), " ", shape_str(p.shape()));
      const Tensor grad = grad_raw.contiguous();
      State& st = state_[name];
      if (!st.exp_avg.defined()) {
        st.exp_avg = zeros(p.shape(), p.dtype());
        st.exp_avg_sq = zeros(p.shape(), p.dtype());
      }
      st.step += 1;
      if (p.dtype() == DType::f32)
        adamw_update<float>(p.data<float>(), grad.data<float>(), st.exp_avg.data<float>(),
                            st.exp_avg_sq.data<float>(), p.numel(), g.lr, g.weight_decay, g.beta1, g.beta2,
                            g.eps, st.step);
      else
        adamw_update<double>(p.data<double>(), grad.data<double>(), st.exp_avg.data<double>(),
                             st.exp_avg_sq.data<double>(), p.numel(), g.lr, g.weight_decay, g.beta1, g.beta2,
                             g.eps, st.step);
    }
  }
}

const AdamW::State* AdamW::state(const std::string& name) const {
  auto it = state_.find(name);
  return it == state_.end() ? nullptr : &it->second;
}

TensorMap AdamW::state_tensors() const {
  TensorMap out;
  for (const auto& [name, st] : state_) {
    out[name + ".exp_avg"] = st.exp_avg;
    out[name + ".exp_avg_sq"] = st.exp_avg_sq;
    out[name + ".step"] = from_vector<int64_t>({st.step}, {});
  }
  return out;
}

MetadataMap AdamW::state_metadata() const {
  MetadataMap m;
  m["optimizer"] = "adamw";
  m["groups"] = std::to_string(groups_.size());
  for (size_t i = 0; i < groups_.size(); ++i) {
    const ParamGroup& g = groups_[i];
    const std::string k = "group." + std::to_string(i) + ".";
    m[k + "name"] = g.name;
    m[k + "lr"] = fmt_double(g.lr);
    m[k + "weight_decay"] = fmt_double(g.weight_decay);
    m[k + "beta1"] = fmt_double(g.beta1);
    m[k + "beta2"] = fmt_double(g.beta2);
    m[k + "eps"] = fmt_double(g.eps);
    std::string names;
    for (const auto& np : g.params) names += (names.empty() ? "" : ",") + np.first;
    m[k + "params"] = names;
  }
  return m;
}

void AdamW::load_state(const TensorMap& tensors, const MetadataMap& meta) {
  KG_CHECK(meta_get(meta, "optimizer") == "adamw", "optimizer state: saved by '", meta_get(meta, "optimizer"),
           "', expected 'adamw'");
  const int64_t n_groups = meta_int(meta, "groups");
  KG_CHECK(n_groups == static_cast<int64_t>(groups_.size()), "optimizer state: has ", n_groups,
           " param groups, the optimizer has ", groups_.size());
  std::vector<ParamGroup> new_groups = groups_;
  std::map<std::string, State> new_state;
  size_t used_tensors = 0;
  for (size_t i = 0; i < groups_.size(); ++i) {
    ParamGroup& g = new_groups[i];
    const std::string k = "group." + std::to_string(i) + ".";
    KG_CHECK(meta_get(meta, k + "name") == g.name, "optimizer state: group ", i, " is '",
             meta_get(meta, k + "name"), "', expected '", g.name, "'");
    std::string names;
    for (const auto& np : g.params) names += (names.empty() ? "" : ",") + np.first;
    KG_CHECK(meta_get(meta, k + "params") == names, "optimizer state: group ", i, " ('", g.name,
             "') holds other parameters than the model's (saved: [", meta_get(meta, k + "params"),
             "], now: [", names, "])");
    g.lr = meta_double(meta, k + "lr");
    g.weight_decay = meta_double(meta, k + "weight_decay");
    g.beta1 = meta_double(meta, k + "beta1");
    g.beta2 = meta_double(meta, k + "beta2");
    g.eps = meta_double(meta, k + "eps");
    for (const auto& [name, p] : g.params) {
      auto s = tensors.find(name + ".step");
      if (s == tensors.end()) {
        KG_CHECK(!tensors.count(name + ".exp_avg"), "optimizer state: '", name, ".exp_avg' without '", name,
                 ".step'");
        continue;
      }
      KG_CHECK(s->second.dtype() == DType::i64 && s->second.numel() == 1, "optimizer state: '", name,
               ".step' must be one i64 value, got ", dtype_name(s->second.dtype()), " ",
               shape_str(s->second.shape()));
      State st;
      st.step = s->second.item<int64_t>();
      KG_CHECK(st.step >= 1, "optimizer state: '", name, ".step' is ", st.step, ", expected >= 1");
      ++used_tensors;
      for (const char* buf : {".exp_avg", ".exp_avg_sq"}) {
        auto it = tensors.find(name + buf);
        KG_CHECK(it != tensors.end(), "optimizer state: missing tensor '", name, buf, "'");
        KG_CHECK(it->second.shape() == p.shape() && it->second.dtype() == p.dtype(), "optimizer state: '",
                 name, buf, "' is ", dtype_name(it->second.dtype()), " ", shape_str(it->second.shape()),
                 ", the parameter is ", dtype_name(p.dtype()), " ", shape_str(p.shape()));
        Tensor copy = it->second.contiguous().clone();
        (std::string(buf) == ".exp_avg" ? st.exp_avg : st.exp_avg_sq) = copy;
        ++used_tensors;
      }
      new_state[name] = std::move(st);
    }
  }
  if (used_tensors != tensors.size()) {
    for (const auto& kv : tensors) {
      const std::string& key = kv.first;
      const size_t dot = key.rfind('.');
      const std::string owner = dot == std::string::npos ? key : key.substr(0, dot);
      KG_CHECK(new_state.count(owner), "optimizer state: tensor '", key,
               "' belongs to no parameter of this optimizer");
    }
  }
  groups_ = std::move(new_groups);
  state_ = std::move(new_state);
}

}  // namespace kg::train
