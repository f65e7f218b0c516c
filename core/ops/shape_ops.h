// Joining and splitting: cat, stack, split, chunk (the views themselves are Tensor members).
#pragma once

#include <vector>

#include "core/tensor.h"

namespace kg {

/// Concatenates along dim; all other sizes and the dtype must match (the error names the first mismatch).
Tensor cat(const std::vector<Tensor>& ts, int64_t dim);
/// Stacks along a new dim (all shapes equal).
Tensor stack(const std::vector<Tensor>& ts, int64_t dim);
/// Views of consecutive pieces of `sizes` along dim (sizes must sum to the dim's size).
std::vector<Tensor> split(const Tensor& x, const std::vector<int64_t>& sizes, int64_t dim);
/// `chunks` views of (nearly) equal size along dim, as torch.chunk.
std::vector<Tensor> chunk(const Tensor& x, int64_t chunks, int64_t dim);

}  // namespace kg
