// sum and mean over dims. The reduction is laid out as (outer, reduced, inner) after permuting the reduced
// dims together, so one loop serves every case; f32 accumulates in double.
#include "core/ops/reduce.h"

#include <algorithm>

#include "core/autograd/node.h"
#include "core/ops.h"
#include "core/ops/dispatch.h"
#include "core/parallel.h"

namespace kg {
namespace {

std::vector<int64_t> normalize_dims(const std::vector<int64_t>& dims, int64_t ndim, const char* op) {
  std::vector<int64_t> r;
  for (int64_t d : dims) r.push_back(normalize_dim(d, ndim, op));
  std::sort(r.begin(), r.end());
  KG_CHECK(std::adjacent_find(r.begin(), r.end()) == r.end(), op, ": a dim is repeated");
  return r;
}

Shape reduced_shape(const Shape& s, const std::vector<int64_t>& dims, bool keepdim) {
  Shape out;
  for (int64_t d = 0; d < static_cast<int64_t>(s.size()); ++d) {
    const bool red = std::binary_search(dims.begin(), dims.end(), d);
    if (!red) {
      out.push_back(s[static_cast<size_t>(d)]);
    } else if (keepdim) {
      out.push_back(1);
    }
  }
  return out;
}

/// Sum of x over dims into a new tensor of reduced_shape(keepdim=true).
Tensor sum_impl(const Tensor& x, const std::vector<int64_t>& dims) {
  const int64_t nd = x.dim();
  // Permute kept dims first, reduced dims last, and view as (kept, reduced).
  std::vector<int64_t> perm;
  int64_t kept = 1, red = 1;
  for (int64_t d = 0; d < nd; ++d)
    if (!std::binary_search(dims.begin(), dims.end(), d)) {
      perm.push_back(d);
      kept *= x.size(d);
    }
  for (int64_t d : dims) {
    perm.push_back(d);
    red *= x.size(d);
  }
  Tensor out = empty(reduced_shape(x.shape(), dims, true), x.dtype());
  // When the reduced dims are the leading ones of a contiguous tensor, sum rows (vectorisable, no copy).
  bool leading = x.is_contiguous();
  for (size_t i = 0; i < dims.size() && leading; ++i) leading = dims[i] == static_cast<int64_t>(i);
  detail::visit_float(x.dtype(), "sum", [&]<class T>() {
    T* po = out.data<T>();
    if (leading && !dims.empty()) {
      const T* px = x.data<T>();
      parallel_for(0, kept, 4096, [&](int64_t b, int64_t e) {
        std::vector<double> acc(static_cast<size_t>(e - b), 0.0);
        for (int64_t r = 0; r < red; ++r) {
          const T* row = px + r * kept;
          for (int64_t j = b; j < e; ++j) acc[static_cast<size_t>(j - b)] += row[j];
        }
        for (int64_t j = b; j < e; ++j) po[j] = static_cast<T>(acc[static_cast<size_t>(j - b)]);
      });
      return;
    }
    Tensor xp = x.permute(perm).contiguous();
    const T* px = xp.data<T>();
    parallel_for(0, kept, std::max<int64_t>(1, 16384 / std::max<int64_t>(red, 1)), [&](int64_t b, int64_t e) {
      for (int64_t j = b; j < e; ++j) {
        // Four independent double sums (interleaved, combined pairwise): one chain waited out the adder's
        // latency on every element. Rows shorter than 4 sum exactly as before.
        const T* row = px + j * red;
        double a0 = 0.0, a1 = 0.0, a2 = 0.0, a3 = 0.0;
        int64_t r = 0;
        for (; r + 4 <= red; r += 4) {
          a0 += row[r];
          a1 += row[r + 1];
          a2 += row[r + 2];
          a3 += row[r + 3];
        }
        for (; r < red; ++r) a0 += row[r];
        po[j] = static_cast<T>((a0 + a1) + (a2 + a3));
      }
    });
  });
  return out;
}

struct SumBackward final : autograd::Node {
  Shape kept_shape;  // the output shape with keepdim
  Shape in_shape;
  std::vector<Tensor> apply(const Tensor& g) override {
    return {g.reshape(kept_shape).expand(in_shape).contiguous()};
  }
  const char* name() const override { return "SumBackward"; }
};

}  // namespace

Tensor sum(const Tensor& x, const std::vector<int64_t>& dims_in, bool keepdim) {
  const std::vector<int64_t> dims = normalize_dims(dims_in, x.dim(), "sum");
  Tensor out;
  {
    NoGradGuard g;  // the permute/contiguous inside are implementation details
    out = sum_impl(x, dims);
    if (!keepdim) out = out.reshape(reduced_shape(x.shape(), dims, false));
  }
  autograd::record<SumBackward>(out, {x}, [&](SumBackward& n) {
    n.kept_shape = reduced_shape(x.shape(), dims, true);
    n.in_shape = x.shape();
  });
  return out;
}

Tensor sum(const Tensor& x) {
  std::vector<int64_t> all(static_cast<size_t>(x.dim()));
  for (int64_t d = 0; d < x.dim(); ++d) all[static_cast<size_t>(d)] = d;
  if (all.empty()) return mul(x, 1.0);
  return sum(x, all, false);
}

Tensor mean(const Tensor& x, const std::vector<int64_t>& dims_in, bool keepdim) {
  const std::vector<int64_t> dims = normalize_dims(dims_in, x.dim(), "mean");
  int64_t count = 1;
  for (int64_t d : dims) count *= x.size(d);
  KG_CHECK(count > 0, "mean: reducing over an empty dim of shape ", shape_str(x.shape()));
  return mul(sum(x, dims, keepdim), 1.0 / static_cast<double>(count));
}

Tensor mean(const Tensor& x) {
  KG_CHECK(x.numel() > 0, "mean: empty tensor");
  return mul(sum(x), 1.0 / static_cast<double>(x.numel()));
}

}  // namespace kg
