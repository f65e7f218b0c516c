// UnaryModule (the Tensor -> Tensor interface), Sequential (a chain of them) and ModuleList (indexed
// children).
#pragma once

#include <cstdint>
#include <memory>
#include <vector>

#include "nn/module.h"

namespace kg::nn {

/// A module with a single-tensor forward. Layers implement it so that Sequential can chain them; multi-input
/// blocks (fusion, graph convolutions, RandLA blocks) are plain Modules with a typed forward instead.
class UnaryModule : public Module {
 public:
  virtual Tensor forward(const Tensor& x) const = 0;
  Tensor operator()(const Tensor& x) const { return forward(x); }
};

/// torch.nn.Sequential: children named "0", "1", ... applied in order.
class Sequential : public UnaryModule {
 public:
  Sequential() = default;
  /// Appends m under the next index and returns it.
  template <typename M>
  std::shared_ptr<M> push_back(std::shared_ptr<M> m) {
    register_module(std::to_string(items_.size()), m);
    items_.push_back(m);
    return m;
  }
  Tensor forward(const Tensor& x) const override;
  int64_t size() const { return static_cast<int64_t>(items_.size()); }
  /// The i-th child as T (throws kg::Error when out of range or of another type).
  template <typename T = UnaryModule>
  std::shared_ptr<T> at(int64_t i) const {
    check_index(i);
    auto p = std::dynamic_pointer_cast<T>(items_[static_cast<size_t>(i)]);
    KG_CHECK(p != nullptr, "Sequential::at(", i, "): child is not of the requested type");
    return p;
  }

 private:
  void check_index(int64_t i) const;
  std::vector<std::shared_ptr<UnaryModule>> items_;
};

/// torch.nn.ModuleList: children named "0", "1", ...; no forward of its own.
class ModuleList : public Module {
 public:
  template <typename M>
  std::shared_ptr<M> push_back(std::shared_ptr<M> m) {
    register_module(std::to_string(items_.size()), m);
    items_.push_back(m);
    return m;
  }
  int64_t size() const { return static_cast<int64_t>(items_.size()); }
  template <typename T = Module>
  std::shared_ptr<T> at(int64_t i) const {
    check_index(i);
    auto p = std::dynamic_pointer_cast<T>(items_[static_cast<size_t>(i)]);
    KG_CHECK(p != nullptr, "ModuleList::at(", i, "): child is not of the requested type");
    return p;
  }

 private:
  void check_index(int64_t i) const;
  std::vector<std::shared_ptr<Module>> items_;
};

}  // namespace kg::nn
