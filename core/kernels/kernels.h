// The kernel table: raw-pointer f32 kernels, one entry per operation, filled once at run time for the best
// ISA this CPU has (ref -> avx2 -> avx512). Ops call kernels() and never name an ISA.
//
// Contract for every entry (docs/kernels.md): outputs first; contiguous pointers; no allocation; no threads
// inside (the op layer splits work with parallel_for) except sgemm, which runs its own blocked, threaded
// driver; any alignment; in-place (y == a) allowed for elementwise entries. The scalar ref/ versions are the
// specification: every SIMD variant is tested against them. Double-precision versions (used by gradcheck)
// are the ref templates in core/kernels/ref/*.h, called directly by the ops for f64 tensors.
// Convolutions (forward, backward input/weight on raw NCHW pointers) are in core/kernels/conv.h.
#pragma once

#include <cstdint>
#include <string>

namespace kg {

enum class Isa { scalar = 0, avx2 = 1, avx512 = 2 };
const char* isa_name(Isa isa);

/// The best ISA of this CPU (cpuid, once), lowered by the environment variable KG_ISA=scalar|avx2|avx512
/// when set (for tests and bug reports; a value above what the CPU has is clamped down, with a warning).
Isa detected_isa();

using UnaryFn = void (*)(float* y, const float* x, int64_t n);
using BinaryFn = void (*)(float* y, const float* a, const float* b, int64_t n);
using ScalarFn = void (*)(float* y, const float* a, float s, int64_t n);
/// Backward of an activation: gx = gy * f'(.) where `s` is the saved input or output (per entry).
using ActBackwardFn = void (*)(float* gx, const float* s, const float* gy, int64_t n);
/// Backward of an activation with a scalar parameter: gx = gy * f'(x; s), x the saved input.
using ScalarBackwardFn = void (*)(float* gx, const float* x, const float* gy, float s, int64_t n);
using ReduceFn = float (*)(const float* x, int64_t n);
/// One row of a k-smallest scan (want >= 1): list_d / list_j hold cnt <= want (distance, column) pairs sorted
/// ascending by distance (equal distances in insertion order); d[q] for q < n is the distance of column j0 +
/// q. Every column but `skip` whose distance is below the current worst (any finite one while cnt < want;
/// never NaN) is inserted after its equals, in ascending column order, the worst dropping out when full.
/// Returns the count.
using TopkScanFn = int64_t (*)(float* list_d, int32_t* list_j, int64_t cnt, int64_t want, const float* d,
                               int64_t n, int64_t j0, int64_t skip);
/// Softmax (log_softmax when log) of each of `rows` contiguous rows of length d: short rows (the K = 16
/// neighbours of attentive pooling), one row at a time in a few vectors.
using SoftmaxRowsFn = void (*)(float* y, const float* x, int64_t rows, int64_t d, bool log);
/// Its backward from the saved output y: gx = y * (g - sum(g * y)), or g - e^y * sum(g) for log_softmax.
using SoftmaxRowsBackwardFn = void (*)(float* gx, const float* y, const float* g, int64_t rows, int64_t d,
                                       bool log);

/// Two sums of one row, in double (the normalisation row kernels below). Trivial on purpose (no member
/// initialisers): the ISA files return it, and must emit no inline special members the linker could share.
struct NormSums {
  double s1, s2;
};
/// {sum(x - shift), sum((x - shift)^2)}: the shifted moments of a batch_norm channel row.
using NormStatsFn = NormSums (*)(const float* x, float shift, int64_t n);
/// {sum(gy), sum(gy * (x - m))}: the gradient sums of a batch_norm channel row.
using NormGradStatsFn = NormSums (*)(const float* x, const float* gy, float m, int64_t n);
/// y = a * (x - m) + c.
using NormAffineFn = void (*)(float* y, const float* x, float m, float a, float c, int64_t n);
/// dx = k1 * gy + k2 * (x - m) + k3.
using NormCombineFn = void (*)(float* dx, const float* x, const float* gy, float m, float k1, float k2,
                               float k3, int64_t n);

struct KernelTable {
  Isa isa = Isa::scalar;

  // y = a op b, elementwise.
  BinaryFn add = nullptr, sub = nullptr, mul = nullptr, div = nullptr, maximum = nullptr, minimum = nullptr;
  // y = a op s.
  ScalarFn add_scalar = nullptr, mul_scalar = nullptr;
  // y += s * a  (axpy; y may not alias a).
  ScalarFn axpy = nullptr;
  // y = x > 0 ? x : s * x, and its backward gx = x > 0 ? gy : s * gy (x the saved input).
  ScalarFn leaky_relu = nullptr;
  ScalarBackwardFn leaky_relu_backward = nullptr;
  // y = f(x).
  UnaryFn neg = nullptr, exp = nullptr, log = nullptr, sqrt = nullptr, abs = nullptr, relu = nullptr,
          sigmoid = nullptr, tanh = nullptr, mish = nullptr;
  // Backward: relu/sigmoid/tanh take the saved output y; mish takes the saved input x.
  ActBackwardFn relu_backward = nullptr, sigmoid_backward = nullptr, tanh_backward = nullptr,
                mish_backward = nullptr;
  TopkScanFn topk_scan = nullptr;
  SoftmaxRowsFn softmax_rows = nullptr;
  SoftmaxRowsBackwardFn softmax_rows_backward = nullptr;
  // Sums accumulate blockwise (not naively left to right) to keep float error low on long vectors.
  ReduceFn sum = nullptr, max = nullptr, min = nullptr;

  // Fused per-row passes of batch_norm / sync_batch_norm (core/ops/norm_rows.h), one sweep each. The sums
  // are returned in double; the SIMD versions add the terms in float vectors over blocks of 1024 values (32
  // or 64 terms per lane) and fold each block into double, so the error is that of a short float sum per
  // block (the ref adds every term in double). affine/combine: in place (y == x, dx == x or dx == gy)
  // allowed.
  NormStatsFn norm_stats = nullptr;
  NormGradStatsFn norm_grad_stats = nullptr;
  NormAffineFn norm_affine = nullptr;
  NormCombineFn norm_combine = nullptr;

  /// C(M,N) = alpha * op(A)(M,K) * op(B)(K,N) + beta * C, row-major, op = transpose when trans_*.
  /// lda/ldb/ldc are row strides of the matrices as stored. beta == 0 overwrites C (NaN in C ignored).
  /// Threaded internally over the whole machine (parallel_for); call it from outside parallel regions.
  void (*sgemm)(bool trans_a, bool trans_b, int64_t M, int64_t N, int64_t K, float alpha, const float* A,
                int64_t lda, const float* B, int64_t ldb, float beta, float* C, int64_t ldc) = nullptr;
};

/// The table for detected_isa(), built on first use (thread-safe).
const KernelTable& kernels();
/// The table for a given ISA, for tests and benchmarks; throws kg::Error if this CPU or build lacks it.
const KernelTable& kernels_for(Isa isa);
/// Whether this CPU and build can run `isa`.
bool isa_supported(Isa isa);

}  // namespace kg
