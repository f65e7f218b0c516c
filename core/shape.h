// Shape helpers: numel, contiguous strides, broadcasting, dim normalisation, printing.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace kg {

using Shape = std::vector<int64_t>;

/// Product of the sizes (1 for a 0-d shape).
int64_t numel_of(const Shape& s);
/// Row-major strides of a contiguous tensor of shape s, in elements.
Shape contiguous_strides(const Shape& s);
/// NumPy broadcasting of two shapes; throws kg::Error naming both shapes when they do not broadcast.
Shape broadcast_shapes(const Shape& a, const Shape& b);
/// Whether `from` broadcasts to `to` (as expand() would allow).
bool broadcastable_to(const Shape& from, const Shape& to);
/// Dim d in [-ndim, ndim) -> [0, ndim); throws kg::Error naming `op` otherwise.
int64_t normalize_dim(int64_t d, int64_t ndim, const char* op);
/// "(2, 3, 4)".
std::string shape_str(const Shape& s);

}  // namespace kg
