// Matrix products: matmul (torch.matmul semantics, batch dims broadcast), bmm, linear; the cross product.
// f32 runs through kernels().sgemm, f64 through ref::gemm_ref<double>. Transposed views are passed to the
// GEMM as transpose flags (no copies); other layouts are made contiguous first. Backward is two GEMMs with
// transposes; gradients of broadcast batch dims are summed inside the GEMM (beta = 1) where the operand is
// a single matrix, else by the engine.
#pragma once

#include <cstdint>

#include "core/tensor.h"

namespace kg {

/// torch.matmul. a: (..., M, K) or (K); b: (..., K, N) or (K). 1-D a is treated as (1, K) and 1-D b as
/// (K, 1), with the added dim removed from the result. Batch dims broadcast: the result is
/// (broadcast(a.batch, b.batch)..., M, N). f32 or f64, same dtype. Backward saves a and b.
/// Throws kg::Error on 0-d operands, mismatched inner sizes, non-broadcastable batch dims, dtype mismatch.
Tensor matmul(const Tensor& a, const Tensor& b);

/// Batched product without broadcasting. a: (B, M, K), b: (B, K, N) -> (B, M, N).
/// Throws kg::Error unless both are 3-D with equal B and matching K.
Tensor bmm(const Tensor& a, const Tensor& b);

/// y = x * weight^T + bias. x: (..., in), weight: (out, in), bias: (out) or undefined -> (..., out).
/// Backward saves x and weight. Throws kg::Error on shape or dtype mismatch.
Tensor linear(const Tensor& x, const Tensor& weight, const Tensor& bias = Tensor());

namespace detail {

/// A matrix operand of a GEMM as stored: op(X) = trans ? X^T : X with row stride ld.
struct GemmOperand {
  bool trans = false;
  int64_t ld = 1;
};

/// How to hand a (rows, cols) matrix with element strides (rs, cs) to a GEMM without copying, or false
/// when the layout needs a contiguous copy (neither stride is 1).
bool gemm_operand(int64_t rows, int64_t cols, int64_t rs, int64_t cs, GemmOperand* out);

/// C_i (M, N) = alpha * op(A_i) * op(B_i) + beta * C_i for i < nb, where X_i starts at X + off_x[i].
/// Folds the batch into one GEMM when the layouts allow it (rows of A stacked, or, when every C_i is the
/// same matrix, the depth dim stacked); runs small independent products in parallel; when all C_i are the
/// same matrix the products are accumulated (beta applies once). T is float (sgemm) or double (ref).
template <class T>
void batched_gemm(int64_t nb, int64_t M, int64_t N, int64_t K, T alpha, const T* A, GemmOperand oa,
                  const int64_t* off_a, const T* B, GemmOperand ob, const int64_t* off_b, T beta, T* C,
                  int64_t ldc, const int64_t* off_c);

}  // namespace detail
/// Cross product of 3-vectors along dim: a, b: (..., 3, ...) broadcasting with each other -> broadcast shape.
/// f32/f64, differentiable in both (composite of slices, mul, sub, cat). Throws when size(dim) != 3.
Tensor cross(const Tensor& a, const Tensor& b, int64_t dim = -1);

}  // namespace kg
