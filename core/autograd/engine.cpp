// Backward engine. Collects the graph below the root iteratively (no recursion: a 10,000-op chain must not
// overflow the stack), counts each node's consumers, and runs nodes once all their consumers have run,
// latest-created first. Gradients for an input are reduced to its shape (broadcasting) and summed here.
#include "core/autograd/engine.h"

#include <atomic>
#include <queue>
#include <unordered_map>

#include "core/autograd/node.h"
#include "core/ops.h"

namespace kg::autograd {
namespace {
thread_local bool tl_grad_enabled = true;
uint64_t next_sequence() {
  static std::atomic<uint64_t> seq{0};
  return ++seq;
}
}  // namespace
}  // namespace kg::autograd

namespace kg {
bool GradMode::is_enabled() { return autograd::tl_grad_enabled; }
void GradMode::set_enabled(bool on) { autograd::tl_grad_enabled = on; }
}  // namespace kg

namespace kg::autograd {

bool any_requires_grad(std::initializer_list<const Tensor*> inputs) {
  if (!GradMode::is_enabled()) return false;
  for (const Tensor* t : inputs)
    if (t && t->defined() && t->requires_grad()) return true;
  return false;
}

bool any_requires_grad(const std::vector<Tensor>& inputs) {
  if (!GradMode::is_enabled()) return false;
  for (const Tensor& t : inputs)
    if (t.defined() && t.requires_grad()) return true;
  return false;
}

void attach(const std::shared_ptr<Node>& node, const Tensor& out, const std::vector<Tensor>& inputs) {
  node->next.resize(inputs.size());
  node->input_shapes.resize(inputs.size());
  node->input_dtypes.resize(inputs.size());
  for (size_t i = 0; i < inputs.size(); ++i) {
    const Tensor& t = inputs[i];
    if (!t.defined()) continue;
    node->input_shapes[i] = t.shape();
    node->input_dtypes[i] = t.dtype();
    if (t.grad_fn()) {
      node->next[i].fn = t.grad_fn();
    } else if (t.impl().requires_grad) {
      node->next[i].leaf = t.impl_ptr();
    }
  }
  node->sequence = next_sequence();
  out.impl().grad_fn = node;
  out.impl().requires_grad = true;
}

void throw_released(const Node& n) {
  KG_FAIL("backward through ", n.name(),
          " a second time: its saved tensors were freed after the first backward. Pass retain_graph=true to "
          "the first backward() if you need to backward twice");
}

Tensor sum_to(const Tensor& g, const Shape& shape) {
  if (g.shape() == shape) return g;
  KG_CHECK(broadcastable_to(shape, g.shape()), "autograd: gradient of shape ", shape_str(g.shape()),
           " cannot be reduced to the input shape ", shape_str(shape));
  const int64_t lead = g.dim() - static_cast<int64_t>(shape.size());
  std::vector<int64_t> dims;
  for (int64_t d = 0; d < g.dim(); ++d) {
    if (d < lead || (shape[static_cast<size_t>(d - lead)] == 1 && g.size(d) != 1)) dims.push_back(d);
  }
  Tensor r = dims.empty() ? g : sum(g, dims, /*keepdim=*/true);
  return r.reshape(shape);
}

namespace {

void accumulate_leaf(TensorImpl& leaf, Tensor g) {
  KG_CHECK(g.shape() == leaf.shape, "autograd: gradient of shape ", shape_str(g.shape()),
           " for a leaf of shape ", shape_str(leaf.shape));
  if (g.dtype() != leaf.dtype) g = g.to(leaf.dtype);
  if (!leaf.grad) {
    // Always a copy: the incoming gradient may alias another input's gradient or the caller's output
    // gradient, and the leaf's .grad is later accumulated into in place.
    leaf.grad = g.clone().impl_ptr();
  } else {
    Tensor acc(leaf.grad);
    add_(acc, g);
  }
}

}  // namespace

void run_backward(const Tensor& root, const Tensor& grad_in, bool retain_graph) {
  KG_CHECK(
      root.requires_grad(),
      "backward(): the tensor does not require grad (no input of the computation had requires_grad set)");
  Tensor grad = grad_in;
  if (!grad.defined()) {
    KG_CHECK(root.numel() == 1, "backward(): a gradient must be given for a non-scalar output of shape ",
             shape_str(root.shape()));
    grad = ones(root.shape(), root.dtype());
  }
  KG_CHECK(grad.shape() == root.shape(), "backward(): gradient shape ", shape_str(grad.shape()),
           " does not match the output shape ", shape_str(root.shape()));
  NoGradGuard no_grad;  // backward is first-order: its ops record nothing

  if (!root.grad_fn()) {  // a leaf
    accumulate_leaf(root.impl(), grad);
    return;
  }

  // 1. Collect the graph iteratively and count consumers of each node.
  std::unordered_map<Node*, int> deps;
  std::vector<Node*> stack{root.grad_fn().get()};
  deps[root.grad_fn().get()] = 0;
  while (!stack.empty()) {
    Node* n = stack.back();
    stack.pop_back();
    for (const Edge& e : n->next) {
      if (!e.fn) continue;
      auto [it, inserted] = deps.try_emplace(e.fn.get(), 0);
      ++it->second;
      if (inserted) stack.push_back(e.fn.get());
    }
  }

  // 2. Kahn's algorithm; among ready nodes the latest created runs first (deterministic order).
  auto later = [](Node* a, Node* b) { return a->sequence < b->sequence; };
  std::priority_queue<Node*, std::vector<Node*>, decltype(later)> ready(later);
  std::unordered_map<Node*, Tensor> pending;
  pending[root.grad_fn().get()] = grad;
  ready.push(root.grad_fn().get());
  // Keep every node alive while we run, even if releasing saved state drops the last other reference.
  std::vector<std::shared_ptr<Node>> keep{root.grad_fn()};

  while (!ready.empty()) {
    Node* n = ready.top();
    ready.pop();
    if (n->released) throw_released(*n);
    Tensor g = std::move(pending[n]);
    pending.erase(n);
    if (auto out = n->retained_output.lock()) {
      out->grad = out->grad ? add(Tensor(out->grad), g).impl_ptr() : g.clone().impl_ptr();
    }
    std::vector<Tensor> grads = n->apply(g);
    KG_CHECK(grads.size() == n->next.size(), "autograd: ", n->name(), " returned ", grads.size(),
             " gradients for ", n->next.size(), " inputs");
    if (!retain_graph) {
      n->release_saved();
      n->released = true;
    }
    for (size_t i = 0; i < n->next.size(); ++i) {
      const Edge& e = n->next[i];
      if (!e.active()) continue;
      Tensor gi = grads[i];
      if (gi.defined()) {
        gi = sum_to(gi, n->input_shapes[i]);
        if (gi.dtype() != n->input_dtypes[i]) gi = gi.to(n->input_dtypes[i]);
      }
      if (e.leaf) {
        if (gi.defined()) accumulate_leaf(*e.leaf, gi);
        continue;
      }
      Node* c = e.fn.get();
      if (gi.defined()) {
        auto it = pending.find(c);
        if (it == pending.end() || !it->second.defined()) {
          pending[c] = gi;
        } else {
          it->second = add(it->second, gi);
        }
      }
      if (--deps[c] == 0) {
        keep.push_back(e.fn);
        if (pending.count(c) && pending[c].defined()) {
          ready.push(c);
        } else {
          // No gradient reached this node: nothing flows below it along this path.
          if (!retain_graph) {
            c->release_saved();
            c->released = true;
          }
          pending.erase(c);
          // Its inputs still wait for it: treat it as having produced no gradient.
          std::vector<Node*> quiet{c};
          while (!quiet.empty()) {
            Node* q = quiet.back();
            quiet.pop_back();
            for (const Edge& qe : q->next) {
              if (!qe.fn) continue;
              Node* qc = qe.fn.get();
              if (--deps[qc] == 0) {
                keep.push_back(qe.fn);
                if (pending.count(qc) && pending[qc].defined()) {
                  ready.push(qc);
                } else {
                  pending.erase(qc);
                  quiet.push_back(qc);
                }
              }
            }
          }
        }
      }
    }
  }
}

}  // namespace kg::autograd
