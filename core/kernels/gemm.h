// The blocked, packed SGEMM driver shared by every ISA (internal to core/kernels). The ISA files provide only
// a micro-kernel and its tile size; packing and blocking live here, compiled without ISA flags.
//
// Packed layouts (zero padded to full tiles):
//   A block (mc x kc): ceil(mc/MR) panels, each kc x MR floats: panel[p*MR + i] = op(A)(i0 + r*MR + i, p0 +
//   p). B block (kc x nc): ceil(nc/NR) panels, each kc x NR floats: panel[p*NR + j] = op(B)(p0 + p, j0 + r*NR
//   + j).
// Loop order (BLIS with the roles of A and B swapped, because C is row-major and vectorised along N):
//   jc (NC) -> pc (KC) -> pack B block (lives in L2) -> ic (MC) -> pack A block -> ir (MR) -> jr (NR) ->
//   ukernel.
// The MR x KC A micro-panel stays in L1 while the jr loop streams B micro-panels from L2.
#pragma once

#include <cstdint>

#include "core/kernels/kernel_abi.h"
#include "core/kernels/kernels.h"

namespace kg::kernels_detail {

/// x rounded up to a multiple of m (x >= 0, m >= 1).
inline int64_t round_up(int64_t x, int64_t m) { return (x + m - 1) / m * m; }

/// Writes the packed A block for rows [i0, i0+mc) and depth [p0, p0+kc) of op(A) into dst.
class GemmASource {
 public:
  virtual ~GemmASource() = default;
  virtual void pack(float* dst, int64_t i0, int64_t mc, int64_t p0, int64_t kc, int mr) const = 0;
  /// The packed block for rows from i0 (a multiple of mr) and depth [p0, p0+kc) if this source holds it
  /// already packed (read in place, no copy), else nullptr.
  virtual const float* packed(int64_t /*i0*/, int64_t /*p0*/, int64_t /*kc*/) const { return nullptr; }
};
/// Writes the packed B block for depth [p0, p0+kc) and columns [j0, j0+nc) of op(B) into dst.
class GemmBSource {
 public:
  virtual ~GemmBSource() = default;
  virtual void pack(float* dst, int64_t p0, int64_t kc, int64_t j0, int64_t nc, int nr) const = 0;
};

/// A plain row-major matrix as GEMM operand A (op = transpose when trans).
class MatrixASource final : public GemmASource {
 public:
  MatrixASource(const float* a, int64_t lda, bool trans, GemmPackAFn fn)
      : a_(a), lda_(lda), trans_(trans), fn_(fn) {}
  void pack(float* dst, int64_t i0, int64_t mc, int64_t p0, int64_t kc, int mr) const override;

 private:
  const float* a_;
  int64_t lda_;
  bool trans_;
  GemmPackAFn fn_;
};
/// A plain row-major matrix as GEMM operand B (op = transpose when trans).
class MatrixBSource final : public GemmBSource {
 public:
  MatrixBSource(const float* b, int64_t ldb, bool trans, GemmPackBFn fn)
      : b_(b), ldb_(ldb), trans_(trans), fn_(fn) {}
  void pack(float* dst, int64_t p0, int64_t kc, int64_t j0, int64_t nc, int nr) const override;

 private:
  const float* b_;
  int64_t ldb_;
  bool trans_;
  GemmPackBFn fn_;
};

/// The implicit im2col matrix of one image as GEMM operand B.
class Im2colBSource final : public GemmBSource {
 public:
  Im2colBSource(const Im2colGeom& g, GemmPackIm2colFn fn) : g_(g), fn_(fn) {}
  void pack(float* dst, int64_t p0, int64_t kc, int64_t j0, int64_t nc, int nr) const override {
    fn_(dst, g_, p0, kc, j0, nc, nr);
  }

 private:
  Im2colGeom g_;
  GemmPackIm2colFn fn_;
};

/// op(B)(p, j) = x[row_base[p] + col_off[j]] as GEMM operand B (tables must outlive the source).
class GatherBSource final : public GemmBSource {
 public:
  GatherBSource(const float* x, const int64_t* row_base, const int32_t* col_off, GemmPackGatherBFn fn)
      : x_(x), row_base_(row_base), col_off_(col_off), fn_(fn) {}
  void pack(float* dst, int64_t p0, int64_t kc, int64_t j0, int64_t nc, int nr) const override {
    fn_(dst, x_, row_base_, col_off_, p0, kc, j0, nc, nr);
  }

 private:
  const float* x_;
  const int64_t* row_base_;
  const int32_t* col_off_;
  GemmPackGatherBFn fn_;
};

/// C(M,N) = alpha * A * B + beta * C over the given sources. When `threaded` and the problem is large enough,
/// splits N (or M when N is narrow) across num_threads() threads with parallel_for; each thread packs into
/// its own cached workspace. Serial when called inside a parallel region.
void gemm_driver(const GemmUkernel& uk, int64_t M, int64_t N, int64_t K, float alpha, const GemmASource& a,
                 const GemmBSource& b, float beta, float* C, int64_t ldc, bool threaded);

/// The micro-kernel (with blocking) used for `isa`, from the kernel tables (dispatch.cpp); throws kg::Error
/// if the build or this CPU lacks it. The switches and blocking tests and benchmarks change are in tuning.h.
const GemmUkernel& gemm_ukernel(Isa isa);
/// The convolution kernels beside it (conv rows, Winograd transforms); the same errors.
const ConvUkernels& conv_ukernels(Isa isa);

/// The KernelTable::sgemm entries, one per ISA.
void sgemm_scalar(bool trans_a, bool trans_b, int64_t M, int64_t N, int64_t K, float alpha, const float* A,
                  int64_t lda, const float* B, int64_t ldb, float beta, float* C, int64_t ldc);
void sgemm_avx2(bool trans_a, bool trans_b, int64_t M, int64_t N, int64_t K, float alpha, const float* A,
                int64_t lda, const float* B, int64_t ldb, float beta, float* C, int64_t ldc);
void sgemm_avx512(bool trans_a, bool trans_b, int64_t M, int64_t N, int64_t K, float alpha, const float* A,
                  int64_t lda, const float* B, int64_t ldb, float beta, float* C, int64_t ldc);

}  // namespace kg::kernels_detail
