// The backend-independent part of Distributed: tensor broadcast with a layout check, scalar reductions, the
// BatchNorm stat reducer and SyncBatchNormScope. Built on the raw collectives of distributed_mpi.cpp or
// distributed_local.cpp (exactly one of them is compiled).
#include <algorithm>
#include <cstring>

#include "nn/batch_norm.h"
#include "train/distributed.h"

namespace kg::train {
namespace {

/// The (dtype, shape) of one tensor folded into one integer; equal layouts give equal codes.
int64_t layout_code(const Tensor& t) {
  uint64_t h = 1469598103934665603ull;
  auto mix = [&](uint64_t v) { h = (h ^ v) * 1099511628211ull; };
  mix(static_cast<uint64_t>(t.dtype()));
  mix(static_cast<uint64_t>(t.dim()));
  for (int64_t d = 0; d < t.dim(); ++d) mix(static_cast<uint64_t>(t.size(d)));
  return static_cast<int64_t>(h >> 1);
}

class GroupStatReducer final : public StatReducer {
 public:
  explicit GroupStatReducer(const Distributed* dist) : dist_(dist) {}
  void sum(double* data, int64_t n) override { dist_->all_reduce_sum(data, n); }

 private:
  const Distributed* dist_;
};

}  // namespace

void Distributed::broadcast(const std::vector<Tensor>& tensors, int root) const {
  KG_CHECK(root >= 0 && root < world_size_, "Distributed::broadcast: root ", root, " outside [0, ",
           world_size_, ")");
  for (size_t i = 0; i < tensors.size(); ++i)
    KG_CHECK(tensors[i].defined(), "Distributed::broadcast: tensor ", i, " is undefined");
  if (world_size_ == 1) return;
  // Layout check: root's count and codes go out; every rank compares and all agree on the first mismatch,
  // so that all of them throw (a rank broadcasting into a tensor of the wrong size would corrupt memory).
  int64_t count = static_cast<int64_t>(tensors.size());
  broadcast_bytes(&count, sizeof(count), root);
  std::vector<int64_t> codes(static_cast<size_t>(count));
  if (rank_ == root)
    for (size_t i = 0; i < tensors.size(); ++i) codes[i] = layout_code(tensors[i]);
  broadcast_bytes(codes.data(), static_cast<int64_t>(codes.size() * sizeof(int64_t)), root);
  const size_t common = std::min(codes.size(), tensors.size());
  double first_bad = codes.size() == tensors.size() ? -1.0 : static_cast<double>(common);
  for (size_t i = 0; i < common; ++i) {
    if (codes[i] != layout_code(tensors[i])) {
      first_bad = static_cast<double>(i);
      break;
    }
  }
  // -1 means "fine here"; the smallest real mismatch wins, so map -1 to +inf for the min.
  double key = first_bad < 0 ? 1e300 : first_bad;
  all_reduce_min(&key, 1);
  KG_CHECK(key >= 1e299, "Distributed::broadcast: the tensor lists differ between ranks (", count,
           " tensors on rank ", root, ", ", tensors.size(), " on rank ", rank_, "); first mismatch at index ",
           static_cast<int64_t>(key),
           key < static_cast<double>(tensors.size())
               ? str(" (here ", dtype_name(tensors[static_cast<size_t>(key)].dtype()), " ",
                     shape_str(tensors[static_cast<size_t>(key)].shape()), ")")
               : std::string());
  for (const Tensor& t : tensors) {
    const int64_t bytes = t.numel() * static_cast<int64_t>(size_of(t.dtype()));
    if (bytes == 0) continue;
    if (t.is_contiguous()) {
      broadcast_bytes(t.raw_data(), bytes, root);
    } else {
      Tensor tmp = t.detach().contiguous();
      broadcast_bytes(tmp.raw_data(), bytes, root);
      copy_into(t, tmp);
    }
  }
}

void Distributed::broadcast_module(const nn::Module& module, int root) const {
  std::vector<Tensor> tensors;
  for (const auto& [name, t] : module.state_dict()) tensors.push_back(t);
  broadcast(tensors, root);
}

double Distributed::all_reduce_sum(double value) const {
  all_reduce_sum(&value, 1);
  return value;
}

int64_t Distributed::all_reduce_sum(int64_t value) const {
  all_reduce_sum(&value, 1);
  return value;
}

std::vector<double> Distributed::all_reduce_sum(std::vector<double> values) const {
  all_reduce_sum(values.data(), static_cast<int64_t>(values.size()));
  return values;
}

double Distributed::all_reduce_mean(double value) const { return all_reduce_sum(value) / world_size_; }

bool Distributed::any(bool flag) const {
  double v = flag ? 1.0 : 0.0;
  all_reduce_max(&v, 1);
  return v > 0;
}

std::shared_ptr<StatReducer> Distributed::stat_reducer() const {
  return std::make_shared<GroupStatReducer>(this);
}

SyncBatchNormScope::SyncBatchNormScope(const Distributed& dist, nn::Module& net, bool enabled) {
  if (enabled && dist.world_size() > 1) scope_.emplace(net, dist.stat_reducer());
}

}  // namespace kg::train
