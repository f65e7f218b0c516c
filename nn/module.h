// nn::Module: named parameters, buffers and child modules, train/eval mode, state_dict and weight files.
// Layers live in their own files (linear.h, conv.h, batch_norm.h, ...); this file holds only the base class.
#pragma once

#include <cstdint>
#include <filesystem>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "core/serialize.h"
#include "core/tensor.h"

namespace kg::nn {

/// What load_state_dict found besides the keys it loaded.
struct LoadResult {
  std::vector<std::string> missing_keys;     // in the module, not in the file
  std::vector<std::string> unexpected_keys;  // in the file, not in the module
};

/// Base class of every layer and network (PyTorch's nn.Module without hooks).
///
/// Parameters, buffers and children are registered under a name (no dots, unique within the module) and
/// reported in registration order with dotted keys ("layer1.0.conv1.weight"), exactly as PyTorch's
/// state_dict() names them, so converted PyTorch weights load key for key. The Tensor returned by
/// register_parameter/register_buffer is a handle to the registered tensor (copies share it): layers keep it
/// as a public member and use it in forward. Loading weights copies values *into* these tensors, so handles
/// stay valid.
///
/// Modules are not copyable (a copy would alias the parameters); hold them in std::shared_ptr.
class Module {
 public:
  Module() = default;
  virtual ~Module() = default;
  Module(const Module&) = delete;
  Module& operator=(const Module&) = delete;

  /// Registers `t` (detached, made a leaf) as a parameter that requires grad. Returns the handle.
  /// Throws kg::Error on an empty name, a dot in it, a duplicate name, an undefined tensor or a
  /// non-floating dtype.
  Tensor register_parameter(const std::string& name, const Tensor& t, bool requires_grad = true);
  /// Registers a buffer (state that is saved but not trained, e.g. BatchNorm running stats). Never requires
  /// grad. Same name rules as register_parameter.
  Tensor register_buffer(const std::string& name, const Tensor& t);
  /// Registers a child module; its entries appear under "name.". Returns the child. Throws on a bad or
  /// duplicate name, a null module, or a module registered as its own descendant.
  template <typename M>
  std::shared_ptr<M> register_module(const std::string& name, std::shared_ptr<M> m) {
    add_child(name, m);
    return m;
  }

  /// (dotted key, tensor) of all parameters of this module and its descendants (depth first, registration
  /// order). A tensor shared by two modules appears once, under its first name (as in PyTorch).
  std::vector<std::pair<std::string, Tensor>> named_parameters(bool recurse = true) const;
  std::vector<std::pair<std::string, Tensor>> named_buffers(bool recurse = true) const;
  std::vector<Tensor> parameters(bool recurse = true) const;
  /// Direct children in registration order.
  const std::vector<std::pair<std::string, std::shared_ptr<Module>>>& named_children() const {
    return children_;
  }
  /// This module ("") and all descendants with dotted names, depth first.
  std::vector<std::pair<std::string, const Module*>> named_modules() const;
  /// The descendant at a dotted path ("layer1.0"), or throws kg::Error naming the missing part.
  std::shared_ptr<Module> submodule(const std::string& path) const;

  /// Sets training mode on this module and every descendant (BatchNorm and Dropout read it).
  void train(bool on = true);
  void eval() { train(false); }
  bool is_training() const { return training_; }

  /// Clears the .grad of every parameter.
  void zero_grad();
  /// Number of parameter elements (shared tensors counted once).
  int64_t num_parameters() const;

  /// Parameters and buffers by dotted key (a tensor shared by two modules appears under both names, as in
  /// PyTorch). The tensors are detached views sharing the module's storage
  /// (as PyTorch's state_dict): clone them if the module will be trained further before they are used.
  TensorMap state_dict() const;
  /// Copies the values of `dict` into the registered tensors (converting dtype where needed), all or nothing:
  /// everything is validated before anything is written. A key whose shape differs always throws; with
  /// `strict`, missing or unexpected keys throw as well. The kg::Error lists every missing, unexpected and
  /// mis-shaped key (with both shapes). `source` names the file in messages.
  LoadResult load_state_dict(const TensorMap& dict, bool strict = true,
                             const std::string& source = "state_dict");

  /// Writes state_dict() as a safetensors file (atomically). Metadata "format" = "kgpose-weights".
  void save_weights(const std::filesystem::path& path) const;
  /// Reads a safetensors file and load_state_dict()s it; errors name the file.
  LoadResult load_weights(const std::filesystem::path& path, bool strict = true);

 private:
  void check_name(const std::string& name) const;
  void add_child(const std::string& name, std::shared_ptr<Module> m);
  // Appends (prefix + key, tensor) of parameters (params) or buffers; `seen` (may be null) skips tensors
  // already listed.
  void collect(const std::string& prefix, bool params, bool recurse,
               std::vector<std::pair<std::string, Tensor>>& out, std::vector<const TensorImpl*>* seen) const;

  std::vector<std::pair<std::string, Tensor>> params_;
  std::vector<std::pair<std::string, Tensor>> buffers_;
  std::vector<std::pair<std::string, std::shared_ptr<Module>>> children_;
  bool training_ = true;
};

}  // namespace kg::nn
