// nn::Module: registration, traversal, train/eval and state_dict loading/saving.
#include "nn/module.h"

#include <algorithm>
#include <sstream>

#include "core/ops.h"

namespace kg::nn {

void Module::check_name(const std::string& name) const {
  KG_CHECK(!name.empty(), "Module: empty name");
  KG_CHECK(name.find('.') == std::string::npos, "Module: name '", name, "' contains a dot");
  auto taken = [&](const auto& v) {
    return std::any_of(v.begin(), v.end(), [&](const auto& e) { return e.first == name; });
  };
  KG_CHECK(!taken(params_) && !taken(buffers_) && !taken(children_), "Module: name '", name,
           "' is already registered");
}

Tensor Module::register_parameter(const std::string& name, const Tensor& t, bool requires_grad) {
  check_name(name);
  KG_CHECK(t.defined(), "Module: parameter '", name, "' is undefined");
  KG_CHECK(t.dtype() == DType::f32 || t.dtype() == DType::f64, "Module: parameter '", name,
           "' must be f32 or f64, got ", dtype_name(t.dtype()));
  // A parameter is a leaf with its own contiguous storage (a view of a temporary would pin that temporary).
  Tensor p = t.is_contiguous() ? t.detach() : t.detach().contiguous();
  p.set_requires_grad(requires_grad);
  params_.emplace_back(name, p);
  return p;
}

Tensor Module::register_buffer(const std::string& name, const Tensor& t) {
  check_name(name);
  KG_CHECK(t.defined(), "Module: buffer '", name, "' is undefined");
  Tensor b = t.detach().contiguous();
  buffers_.emplace_back(name, b);
  return b;
}

void Module::add_child(const std::string& name, std::shared_ptr<Module> m) {
  check_name(name);
  KG_CHECK(m != nullptr, "Module: child '", name, "' is null");
  for (const auto& [n, mod] : m->named_modules())
    KG_CHECK(mod != this, "Module: registering '", name, "' would make a cycle");
  children_.emplace_back(name, std::move(m));
}

void Module::collect(const std::string& prefix, bool params, bool recurse,
                     std::vector<std::pair<std::string, Tensor>>& out,
                     std::vector<const TensorImpl*>* seen) const {
  for (const auto& [name, t] : params ? params_ : buffers_) {
    if (seen) {
      const TensorImpl* key = &t.impl();
      if (std::find(seen->begin(), seen->end(), key) != seen->end()) continue;
      seen->push_back(key);
    }
    out.emplace_back(prefix + name, t);
  }
  if (!recurse) return;
  for (const auto& [name, child] : children_) child->collect(prefix + name + ".", params, true, out, seen);
}

std::vector<std::pair<std::string, Tensor>> Module::named_parameters(bool recurse) const {
  std::vector<std::pair<std::string, Tensor>> out;
  std::vector<const TensorImpl*> seen;
  collect("", true, recurse, out, &seen);
  return out;
}

std::vector<std::pair<std::string, Tensor>> Module::named_buffers(bool recurse) const {
  std::vector<std::pair<std::string, Tensor>> out;
  std::vector<const TensorImpl*> seen;
  collect("", false, recurse, out, &seen);
  return out;
}

std::vector<Tensor> Module::parameters(bool recurse) const {
  std::vector<Tensor> out;
  for (auto& [n, t] : named_parameters(recurse)) out.push_back(t);
  return out;
}

std::vector<std::pair<std::string, const Module*>> Module::named_modules() const {
  std::vector<std::pair<std::string, const Module*>> out;
  // Iterative depth-first walk (pre-order, children in registration order).
  std::vector<std::pair<std::string, const Module*>> stack{{"", this}};
  while (!stack.empty()) {
    auto [name, m] = stack.back();
    stack.pop_back();
    out.emplace_back(name, m);
    for (auto it = m->children_.rbegin(); it != m->children_.rend(); ++it)
      stack.emplace_back(name.empty() ? it->first : name + "." + it->first, it->second.get());
  }
  return out;
}

std::shared_ptr<Module> Module::submodule(const std::string& path) const {
  const Module* cur = this;
  std::shared_ptr<Module> found;
  std::stringstream ss(path);
  std::string part, walked;
  while (std::getline(ss, part, '.')) {
    auto it = std::find_if(cur->children_.begin(), cur->children_.end(),
                           [&](const auto& e) { return e.first == part; });
    KG_CHECK(it != cur->children_.end(), "Module::submodule: no child '", part, "' in '", walked, "' (path '",
             path, "')");
    found = it->second;
    cur = found.get();
    walked += (walked.empty() ? "" : ".") + part;
  }
  KG_CHECK(found != nullptr, "Module::submodule: empty path");
  return found;
}

void Module::train(bool on) {
  training_ = on;
  for (auto& [n, c] : children_) c->train(on);
}

void Module::zero_grad() {
  for (auto& [n, p] : named_parameters()) p.zero_grad();
}

int64_t Module::num_parameters() const {
  int64_t n = 0;
  for (auto& [k, p] : named_parameters()) n += p.numel();
  return n;
}

TensorMap Module::state_dict() const {
  std::vector<std::pair<std::string, Tensor>> all;
  collect("", true, true, all, nullptr);
  collect("", false, true, all, nullptr);
  TensorMap out;
  for (auto& [k, t] : all) out.emplace(k, t.detach());
  return out;
}

LoadResult Module::load_state_dict(const TensorMap& dict, bool strict, const std::string& source) {
  std::vector<std::pair<std::string, Tensor>> mine;
  collect("", true, true, mine, nullptr);
  collect("", false, true, mine, nullptr);

  LoadResult res;
  std::vector<std::string> misshaped;
  std::vector<std::pair<Tensor, Tensor>> copies;  // (destination, source)
  for (const auto& [k, t] : mine) {
    auto it = dict.find(k);
    if (it == dict.end()) {
      res.missing_keys.push_back(k);
      continue;
    }
    const Tensor& src = it->second;
    if (src.shape() != t.shape()) {
      misshaped.push_back(k + " (expected " + shape_str(t.shape()) + ", got " + shape_str(src.shape()) + ")");
      continue;
    }
    copies.emplace_back(t, src);
  }
  for (const auto& entry : dict) {
    const std::string& k = entry.first;
    const bool known = std::any_of(mine.begin(), mine.end(), [&](const auto& e) { return e.first == k; });
    if (!known) res.unexpected_keys.push_back(k);
  }

  const bool fail =
      !misshaped.empty() || (strict && (!res.missing_keys.empty() || !res.unexpected_keys.empty()));
  if (fail) {
    std::ostringstream os;
    os << "load_state_dict(" << source << "): ";
    auto list = [&](const char* what, const std::vector<std::string>& keys) {
      if (keys.empty()) return;
      os << "\n  " << what << " (" << keys.size() << "):";
      for (const auto& k : keys) os << " " << k << ";";
    };
    list("mis-shaped keys", misshaped);
    if (strict) {
      list("missing keys", res.missing_keys);
      list("unexpected keys", res.unexpected_keys);
    }
    KG_FAIL(os.str());
  }
  NoGradGuard ng;
  for (auto& [dst, src] : copies) copy_into(dst, src);
  return res;
}

void Module::save_weights(const std::filesystem::path& path) const {
  save_safetensors(path, state_dict(), {{"format", "kgpose-weights"}});
}

LoadResult Module::load_weights(const std::filesystem::path& path, bool strict) {
  return load_state_dict(load_safetensors(path), strict, path.string());
}

}  // namespace kg::nn
