// Tuning of the GEMM and convolution kernels: which paths run, the GEMM micro-kernels' tiles and blocking,
// the Winograd chunking. Only tests and benchmarks include this header and change it; the ops and everything
// above never do, so a product run always has the defaults (KG_CONV_WINOGRAD=0 in the environment switches
// Winograd off at start-up, to compare rounding in a bug report). Nothing here may change while a kernel
// runs.
#pragma once

#include <cstdint>

#include "core/kernels/kernels.h"

namespace kg::kernels_detail {

struct GemmUkernel;

struct KernelTuning {
  bool gemm_dot = true;      // sgemm's dot-product path (AVX-512; C = A B^T, a small C over a long depth)
  bool gemm_prepack = true;  // an A the threads would pack three or more times is packed once up front
  bool gemm_tail_sharing = true;  // a thread that has finished computes MR-row panels of the others' last
                                  // blocks (results are bit-identical either way)
  int gemm_tail_owner_delay_us =
      0;                      // the owners wait this long before their own last panels (tests of sharing)
  bool conv_rows = true;      // backward weight's in-place row path (stride 1, <= 64 output channels)
  bool conv_winograd = true;  // Winograd F(2x2, 3x3) for large enough 3x3 stride-1 layers (AVX-512)
  int64_t winograd_chunk_tiles =
      0;  // tiles per Winograd chunk (a multiple of 32; 0 = chosen by size); while
          // set, Winograd also takes shapes with fewer tiles or channels than it would
};

/// The tuning every kernel reads (defaults, conv_winograd from KG_CONV_WINOGRAD).
KernelTuning& kernel_tuning();

/// Sets `t` for its lifetime and restores the previous tuning.
class KernelTuningScope {
 public:
  explicit KernelTuningScope(const KernelTuning& t) : prev_(kernel_tuning()) { kernel_tuning() = t; }
  ~KernelTuningScope() { kernel_tuning() = prev_; }
  KernelTuningScope(const KernelTuningScope&) = delete;
  KernelTuningScope& operator=(const KernelTuningScope&) = delete;

 private:
  KernelTuning prev_;
};

/// The GEMM micro-kernel entry of `isa` in the kernel tables, writable: benchmarks swap its tile or blocking.
/// Throws kg::Error when the build or this CPU lacks `isa`.
GemmUkernel& mutable_gemm_ukernel(Isa isa);
/// Overrides the blocking of `isa`'s micro-kernel; throws kg::Error unless mc and nc are multiples of its
/// tile.
void set_gemm_blocking(Isa isa, int64_t mc, int64_t kc, int64_t nc);

/// Introspection for tests: the panels computed by threads other than their owner so far (tail sharing), and
/// the driver's choices for a threaded product of M rows, N columns and depth K into C (rows ldc floats
/// apart) on `threads` threads with a plain A: whether it splits N among them (else M), and whether it runs
/// into a staging copy of C (a split over N whose ranges conflict in C).
int64_t gemm_tail_panels_helped();
bool gemm_splits_over_n(Isa isa, int64_t M, int64_t N, int64_t K, const float* C, int64_t ldc, int threads);
bool gemm_stages_c(Isa isa, int64_t M, int64_t N, int64_t K, const float* C, int64_t ldc, int threads);

}  // namespace kg::kernels_detail
