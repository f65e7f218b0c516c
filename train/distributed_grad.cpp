// GradientReducer: bucket assignment, packing into one flat buffer per bucket (plus one presence flag per
// parameter, so that "no gradient anywhere" survives the reduction), and unpacking of the means.
#include "train/distributed_grad.h"

#include <type_traits>

#include "core/ops.h"

namespace kg::train {
namespace {

/// f(<float>) or f(<double>) for the bucket's dtype (buckets hold only these two).
template <class F>
void by_dtype(DType d, F&& f) {
  if (d == DType::f32)
    f.template operator()<float>();
  else
    f.template operator()<double>();
}

template <class T>
std::vector<T>& buffer_of(std::vector<float>& f32, std::vector<double>& f64) {
  if constexpr (std::is_same_v<T, float>)
    return f32;
  else
    return f64;
}

}  // namespace

GradientReducer::GradientReducer(const Distributed& dist, std::vector<NamedParameter> params,
                                 int64_t bucket_bytes)
    : dist_(dist), params_(std::move(params)) {
  KG_CHECK(bucket_bytes >= 1, "GradientReducer: bucket_bytes must be >= 1, got ", bucket_bytes);
  bucket_of_.assign(params_.size(), -1);
  marked_.assign(params_.size(), false);
  // One open bucket per dtype; parameters in reverse order (backward produces the last layers' gradients
  // first).
  int64_t open[2] = {-1, -1};
  for (size_t k = params_.size(); k-- > 0;) {
    const auto& [name, p] = params_[k];
    KG_CHECK(p.defined(), "GradientReducer: parameter '", name, "' is undefined");
    KG_CHECK(p.dtype() == DType::f32 || p.dtype() == DType::f64, "GradientReducer: parameter '", name,
             "' has dtype ", dtype_name(p.dtype()), ", expected f32 or f64");
    const int slot = p.dtype() == DType::f32 ? 0 : 1;
    const int64_t bytes = p.numel() * static_cast<int64_t>(size_of(p.dtype()));
    int64_t& b = open[slot];
    if (b >= 0) {
      const Bucket& cur = buckets_[static_cast<size_t>(b)];
      if ((cur.numel * static_cast<int64_t>(size_of(cur.dtype)) + bytes) > bucket_bytes) b = -1;
    }
    if (b < 0) {
      b = static_cast<int64_t>(buckets_.size());
      buckets_.emplace_back();
      buckets_.back().dtype = p.dtype();
    }
    Bucket& bk = buckets_[static_cast<size_t>(b)];
    bk.params.push_back(k);
    bk.offsets.push_back(bk.numel);
    bk.numel += p.numel();
    bucket_of_[k] = b;
  }
}

GradientReducer::~GradientReducer() {
  for (Bucket& b : buckets_) {
    if (!b.started || b.handle == 0) continue;
    try {
      dist_.wait(b.handle);
    } catch (...) {
      // Destructors must not throw; the group is broken anyway if a wait fails here.
    }
  }
}

std::vector<std::string> GradientReducer::bucket_names(int64_t b) const {
  KG_CHECK(b >= 0 && b < num_buckets(), "GradientReducer: bucket ", b, " outside [0, ", num_buckets(), ")");
  std::vector<std::string> names;
  for (size_t k : buckets_[static_cast<size_t>(b)].params) names.push_back(params_[k].first);
  return names;
}

int64_t GradientReducer::bucket_of(size_t param_index) const {
  KG_CHECK(param_index < params_.size(), "GradientReducer: parameter index ", param_index, " outside [0, ",
           params_.size(), ")");
  return bucket_of_[param_index];
}

int64_t GradientReducer::buffer_bytes() const {
  int64_t total = 0;
  for (const Bucket& b : buckets_)
    total += (b.numel + static_cast<int64_t>(b.params.size())) * static_cast<int64_t>(size_of(b.dtype));
  return total;
}

void GradientReducer::all_reduce_mean() {
  if (dist_.world_size() == 1) return;
  for (int64_t b = 0; b < num_buckets(); ++b)
    if (!buckets_[static_cast<size_t>(b)].started) start_bucket(b);
  finish();
}

void GradientReducer::start_bucket(int64_t index) {
  KG_CHECK(index >= 0 && index < num_buckets(), "GradientReducer: bucket ", index, " outside [0, ",
           num_buckets(), ")");
  Bucket& b = buckets_[static_cast<size_t>(index)];
  KG_CHECK(!b.started, "GradientReducer: bucket ", index, " was already started in this step");
  if (dist_.world_size() == 1) {
    b.started = true;
    return;
  }
  by_dtype(b.dtype, [&]<class T>() {
    std::vector<T>& buf = buffer_of<T>(b.f32, b.f64);
    const size_t n = static_cast<size_t>(b.numel) + b.params.size();
    buf.assign(n, T(0));
    for (size_t j = 0; j < b.params.size(); ++j) {
      const Tensor& p = params_[b.params[j]].second;
      const Tensor g = p.grad();
      if (!g.defined()) continue;
      KG_CHECK(g.shape() == p.shape(), "GradientReducer: gradient of '", params_[b.params[j]].first, "' is ",
               shape_str(g.shape()), ", expected ", shape_str(p.shape()));
      copy_into(from_blob(buf.data() + b.offsets[j], p.shape(), b.dtype), g);
      buf[static_cast<size_t>(b.numel) + j] = T(1);
    }
    b.handle = dist_.start_all_reduce_sum(buf.data(), static_cast<int64_t>(n));
  });
  b.started = true;
}

void GradientReducer::mark_ready(size_t param_index) {
  const int64_t bi = bucket_of(param_index);
  KG_CHECK(!marked_[param_index], "GradientReducer: parameter '", params_[param_index].first,
           "' was already marked ready in this step");
  marked_[param_index] = true;
  Bucket& b = buckets_[static_cast<size_t>(bi)];
  if (++b.ready == b.params.size() && !b.started) start_bucket(bi);
}

void GradientReducer::unpack(Bucket& b) {
  by_dtype(b.dtype, [&]<class T>() {
    std::vector<T>& buf = buffer_of<T>(b.f32, b.f64);
    const T w = static_cast<T>(dist_.world_size());
    for (int64_t i = 0; i < b.numel; ++i) buf[static_cast<size_t>(i)] /= w;
    for (size_t j = 0; j < b.params.size(); ++j) {
      Tensor& p = params_[b.params[j]].second;
      if (buf[static_cast<size_t>(b.numel) + j] == T(0)) continue;  // no rank had a gradient: stay undefined
      const Tensor mean = from_blob(buf.data() + b.offsets[j], p.shape(), b.dtype);
      Tensor g = p.grad();
      if (g.defined() && g.is_contiguous() && g.dtype() == b.dtype)
        copy_into(g, mean);
      else
        p.set_grad(mean.clone());
    }
  });
}

void GradientReducer::finish() {
  for (int64_t i = 0; i < num_buckets(); ++i)
    if (!buckets_[static_cast<size_t>(i)].started) start_bucket(i);
  for (Bucket& b : buckets_) {
    if (dist_.world_size() > 1) {
      dist_.wait(b.handle);
      unpack(b);
    }
    b.started = false;
    b.ready = 0;
    b.handle = 0;
  }
  marked_.assign(params_.size(), false);
}

}  // namespace kg::train
