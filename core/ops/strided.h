// Strided loops shared by the op files: coalesced N-d iteration over up to three operands with their own
// strides (elements), parallel over the outer dims. Internal to core/ops; not part of the public API.
#pragma once

#include <array>
#include <cstdint>
#include <vector>

#include "core/parallel.h"
#include "core/shape.h"

namespace kg::detail {

/// The loop nest of `shape` for NOps operands after merging dims that are contiguous for every operand and
/// dropping size-1 dims. inner() is the last (fastest) dim.
template <int NOps>
struct StridedLoop {
  std::vector<int64_t> sizes;                      // outer ... inner
  std::array<std::vector<int64_t>, NOps> strides;  // same length as sizes

  StridedLoop(const Shape& shape, const std::array<const Shape*, NOps>& op_strides) {
    for (size_t d = 0; d < shape.size(); ++d) {
      if (shape[d] == 1) continue;
      bool merge = !sizes.empty();
      for (int k = 0; k < NOps && merge; ++k) merge = strides[k].back() == (*op_strides[k])[d] * shape[d];
      if (merge) {
        sizes.back() *= shape[d];
        for (int k = 0; k < NOps; ++k) strides[k].back() = (*op_strides[k])[d];
      } else {
        sizes.push_back(shape[d]);
        for (int k = 0; k < NOps; ++k) strides[k].push_back((*op_strides[k])[d]);
      }
    }
    if (sizes.empty()) {
      sizes.push_back(1);
      for (int k = 0; k < NOps; ++k) strides[k].push_back(1);
    }
  }
  int64_t inner() const { return sizes.back(); }
  int64_t outer_count() const {
    int64_t n = 1;
    for (size_t d = 0; d + 1 < sizes.size(); ++d) n *= sizes[d];
    return n;
  }
  /// Calls fn(offsets, inner_strides, inner_len) for every inner row, rows split across threads when large.
  template <typename Fn>
  void run(Fn&& fn, int64_t grain_elems = 32768) const {
    const int64_t rows = outer_count();
    const int64_t len = inner();
    std::array<int64_t, NOps> inner_st;
    for (int k = 0; k < NOps; ++k) inner_st[k] = strides[k].back();
    const int64_t grain = std::max<int64_t>(1, grain_elems / std::max<int64_t>(len, 1));
    const size_t nd = sizes.size() - 1;
    parallel_for(0, rows, grain, [&](int64_t r0, int64_t r1) {
      std::vector<int64_t> idx(nd);
      std::array<int64_t, NOps> off{};
      int64_t rem = r0;
      for (size_t d = nd; d-- > 0;) {
        idx[d] = rem % sizes[d];
        rem /= sizes[d];
        for (int k = 0; k < NOps; ++k) off[k] += idx[d] * strides[k][d];
      }
      for (int64_t r = r0; r < r1; ++r) {
        fn(off, inner_st, len);
        for (size_t d = nd; d-- > 0;) {  // increment the odometer
          for (int k = 0; k < NOps; ++k) off[k] += strides[k][d];
          if (++idx[d] < sizes[d]) break;
          for (int k = 0; k < NOps; ++k) off[k] -= strides[k][d] * sizes[d];
          idx[d] = 0;
        }
      }
    });
  }
};

/// A contiguous tensor of shape s seen as (outer, d, inner) around `dim`: the layout of reductions and
/// softmax over one dim.
struct Layout3 {
  int64_t outer = 1, d = 1, inner = 1;
};
inline Layout3 layout_around(const Shape& s, int64_t dim) {
  Layout3 l;
  for (int64_t i = 0; i < dim; ++i) l.outer *= s[static_cast<size_t>(i)];
  l.d = s[static_cast<size_t>(dim)];
  for (size_t i = static_cast<size_t>(dim) + 1; i < s.size(); ++i) l.inner *= s[i];
  return l;
}

}  // namespace kg::detail
