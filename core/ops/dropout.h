// Dropout: inverted dropout of elements (dropout) or of whole channels (dropout2d), masks drawn from a
// Generator.
#pragma once

#include "core/tensor.h"

namespace kg {

class Generator;

/// Inverted dropout: in training each element is zeroed with probability p and the rest scaled by 1/(1-p);
/// p = 1 zeroes everything. Identity (x itself) when !train or p == 0. The mask (0 or 1/(1-p), x's dtype) is
/// drawn from `gen` in row-major order and saved for backward (gx = g * mask). Throws unless 0 <= p <= 1.
Tensor dropout(const Tensor& x, double p, bool train, Generator& gen);
/// Channel-wise dropout: x: (B, C, ...) with dim >= 2; whole (b, c) planes are zeroed together (one draw per
/// (b, c), row-major). Otherwise as dropout; saves the (B, C, 1, ...) mask.
Tensor dropout2d(const Tensor& x, double p, bool train, Generator& gen);

}  // namespace kg
