// autograd::Node: one backward function of the graph, and record<NodeT>() which ops use to wire it.
//
// Every node has exactly one output (the tensor whose grad_fn it is) and one edge per differentiable input.
// apply(grad_out) returns one gradient per input, or an undefined Tensor where the input needs none
// (check needs_grad(i) first). Gradients may come back with the *broadcast* shape: the engine reduces them
// to the input's shape with sum_to and accumulates them; ops never do either.
#pragma once

#include <cstdint>
#include <memory>
#include <vector>

#include "core/autograd/grad_mode.h"
#include "core/tensor.h"

namespace kg::autograd {

/// Where the gradient of one input goes: to the node that produced it, to a leaf's .grad, or nowhere.
struct Edge {
  std::shared_ptr<Node> fn;
  std::shared_ptr<TensorImpl> leaf;
  bool active() const { return fn != nullptr || leaf != nullptr; }
};

class Node {
 public:
  virtual ~Node() = default;
  /// grad_out has the output's shape and dtype; returns one entry per input.
  virtual std::vector<Tensor> apply(const Tensor& grad_out) = 0;
  virtual const char* name() const = 0;
  /// Drops saved tensors after a backward without retain_graph. Nodes that save tensors override it.
  virtual void release_saved() {}

  bool needs_grad(size_t i) const { return i < next.size() && next[i].active(); }

  std::vector<Edge> next;
  std::vector<Shape> input_shapes;
  std::vector<DType> input_dtypes;
  std::weak_ptr<TensorImpl> retained_output;  // set by Tensor::retain_grad(): gets the gradient in .grad
  uint64_t sequence = 0;  // creation order: the engine runs later nodes first among the ready ones
  bool released = false;
};

/// Whether any of `inputs` takes part in a graph (requires grad), while grad mode is on.
bool any_requires_grad(std::initializer_list<const Tensor*> inputs);
bool any_requires_grad(const std::vector<Tensor>& inputs);

/// Makes the edges of `node` point at `inputs` and sets it as out's grad_fn.
void attach(const std::shared_ptr<Node>& node, const Tensor& out, const std::vector<Tensor>& inputs);

/// Creates NodeT, lets `init` fill its saved state, and attaches it to out — only if grad mode is on and
/// some input requires grad; otherwise does nothing (init is not called). Returns the node or nullptr.
template <typename NodeT, typename Init>
std::shared_ptr<NodeT> record(const Tensor& out, const std::vector<Tensor>& inputs, Init&& init) {
  if (!any_requires_grad(inputs)) return nullptr;
  auto node = std::make_shared<NodeT>();
  init(*node);
  attach(node, out, inputs);
  return node;
}
template <typename NodeT>
std::shared_ptr<NodeT> record(const Tensor& out, const std::vector<Tensor>& inputs) {
  return record<NodeT>(out, inputs, [](NodeT&) {});
}

/// Throws the standard error for a node whose saved tensors were freed.
[[noreturn]] void throw_released(const Node& n);

}  // namespace kg::autograd
