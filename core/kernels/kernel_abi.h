// The kernel ABI: what the ISA files (ref/, avx2/, avx512/) export to the dispatch point (dispatch.cpp), by
// kernel family — the GEMM micro-kernel with its packing and dot-product variant (GemmUkernel), the
// convolution kernels beside it (ConvUkernels: conv rows, Winograd transforms), and the fill functions of the
// KernelTable's elementwise, select (topk_scan) and normalisation entries. Deliberately tiny and free of
// inline code, because the ISA files (compiled with -mavx2/-mavx512*) include it: an inline function emitted
// there could be picked by the linker for scalar callers (SIGILL on older CPUs).
#pragma once

#include <cstdint>

namespace kg {
struct KernelTable;
enum class Isa;  // kernels.h
}  // namespace kg

namespace kg::kernels_detail {

/// C[i*ldc + j] (i < MR, j < NR) = alpha * sum_p a[p*MR + i] * b[p*NR + j] + beta * C; beta == 0 never reads
/// C. a and b are 64-byte aligned packed panels; kc >= 1.
using GemmUkernelFn = void (*)(int64_t kc, const float* a, const float* b, float* c, int64_t ldc, float alpha,
                               float beta);

/// How far ahead (in depth steps) the indirect micro-kernels read b_off to prefetch B rows.
inline constexpr int64_t kIndirectReadAhead = 16;

/// Indirect micro-kernel for direct convolution: like GemmUkernelFn, but row p of B is read straight from
/// memory at b + b_off[p] (NR floats, unaligned, no packing). When `bias` is not null the tile starts from
/// bias[i] in row i and overwrites C; otherwise C is overwritten when !accumulate and added to when
/// accumulate. b_off must stay readable for kIndirectReadAhead entries past kc (kernels read ahead to
/// prefetch; any value).
using GemmIndirectUkernelFn = void (*)(int64_t kc, const float* a, const float* b, const int64_t* b_off,
                                       float* c, int64_t ldc, const float* bias, bool accumulate);

/// One image's geometry for packing GEMM B panels straight from an NCHW image (implicit im2col):
/// op(B)(k, n) = x[c, oh*sh - ph + kh*dh, ow*sw - pw + kw*dw] (0 outside), k = (c*KH + kh)*KW + kw, n = oh*OW
/// + ow; when ones_row, row k = C*KH*KW is all ones (the bias folded into the GEMM as an extra depth step).
struct Im2colGeom {
  const float* x = nullptr;
  int64_t C = 0, H = 0, W = 0, KH = 0, KW = 0, stride_h = 1, stride_w = 1, pad_h = 0, pad_w = 0, dil_h = 1,
          dil_w = 1, OH = 0, OW = 0;
  bool ones_row = false;
};

/// Packs rows [i0, i0+mc) x depth [p0, p0+kc) of op(A) (A[i*lda+p], or A[p*lda+i] when trans) (gemm.h
/// layout).
using GemmPackAFn = void (*)(float* dst, const float* a, int64_t lda, bool trans, int64_t i0, int64_t mc,
                             int64_t p0, int64_t kc, int mr);
/// Packs rows [i0, i0+mc) x depth [p0, p0+kc) of A'(c, o*kk + t) = w[(o*rows + c)*kk + kk-1-t] (gemm.h
/// layout): the weights w (O x rows x kk) transposed and their kk taps reversed, the A operand of conv
/// backward input run as a forward convolution.
using GemmPackAFlippedFn = void (*)(float* dst, const float* w, int64_t rows, int64_t kk, int64_t i0,
                                    int64_t mc, int64_t p0, int64_t kc, int mr);
/// Packs depth [p0, p0+kc) x columns [j0, j0+nc) of op(B) (B[p*ldb+j], or B[j*ldb+p] when trans).
using GemmPackBFn = void (*)(float* dst, const float* b, int64_t ldb, bool trans, int64_t p0, int64_t kc,
                             int64_t j0, int64_t nc, int nr);
/// Packs depth [p0, p0+kc) x columns [j0, j0+nc) of the implicit im2col matrix of g.
using GemmPackIm2colFn = void (*)(float* dst, const Im2colGeom& g, int64_t p0, int64_t kc, int64_t j0,
                                  int64_t nc, int nr);

/// Packs depth [p0, p0+kc) x columns [j0, j0+nc) of op(B)(p, j) = x[row_base[p] + col_off[j]] (a matrix given
/// by two offset tables, e.g. the transposed im2col matrix of a zero-padded image).
using GemmPackGatherBFn = void (*)(float* dst, const float* x, const int64_t* row_base,
                                   const int32_t* col_off, int64_t p0, int64_t kc, int64_t j0, int64_t nc,
                                   int nr);

/// Dot-product GEMM (AVX-512 only): c[i*ldc + j] += sum_{p < K} A[i*lda + p] * B[j*ldb + p] for i < M, j < N,
/// i.e. C += A * B^T with both operands contiguous along the depth (no packing). For a small C over a long
/// depth.
using GemmDotFn = void (*)(int64_t M, int64_t N, int64_t K, const float* A, int64_t lda, const float* B,
                           int64_t ldb, float* c, int64_t ldc);

/// Conv backward weight with the image read in place (conv.cpp): for each tile row i < mr and column j < 16 *
/// nv, c[i*ldc + j] += sum_{p < kc} rows[i][p] * b[(j / 16) * b_group + p * 16 + j % 16]: the rows are
/// stretches of the zero-padded input (one per (channel, tap)), b holds gy transposed in groups of 16 output
/// channels.
using ConvRowsUkernelFn = void (*)(int64_t kc, const float* const* rows, const float* b, int64_t b_group,
                                   float* c, int64_t ldc);
struct ConvRowsUkernel {
  int mr = 0;                      // tile rows
  ConvRowsUkernelFn fn = nullptr;  // null where the ISA has none
};

/// Winograd F(2x2, 3x3) geometry (winograd.cpp): images x (B, C, H, W) -> y (B, O, OH, OW) of a 3x3, stride-1
/// convolution with padding (pad_h, pad_w), covered by TY x TX tiles of 2 x 2 outputs per image; tile t =
/// (b*TY + ty)*TX + tx reads the 4 x 4 input patch at rows 2ty - pad_h + r, columns 2tx - pad_w + s (zero
/// outside).
struct WinoGeom {
  int64_t B = 1, C = 1, H = 1, W = 1, O = 1, OH = 1, OW = 1, pad_h = 1, pad_w = 1, TY = 1, TX = 1;
};
/// Input transform of channels [c0, c1) and tiles [t0, t1): V_xi(c, t) = (B^T d B)_xi of the tile's patch d,
/// written to v[xi*xi_stride + (q/32)*block_stride + c*c_stride + q%32] with q = t - tbase: the GEMM's packed
/// B panels, 32 tiles wide, depth c (c_stride 32, block_stride 32 C), or plain rows over the tiles (c_stride
/// = the row length, block_stride 32). Lanes of other tiles are not written.
using WinoInputFn = void (*)(const WinoGeom& g, const float* x, int64_t c0, int64_t c1, int64_t t0,
                             int64_t t1, int64_t tbase, float* v, int64_t c_stride, int64_t xi_stride,
                             int64_t block_stride);
/// Output transform of channels [o0, o1) and tiles [t0, t1): the 2 x 2 outputs (A^T M A) + bias[o] (bias may
/// be null) of M_xi(o, t) = m[xi*xi_stride + o*ldm + t - tbase], written to y (B, O, OH, OW), clipped at OH,
/// OW.
using WinoOutputFn = void (*)(const WinoGeom& g, const float* m, int64_t xi_stride, int64_t ldm,
                              int64_t tbase, const float* bias, int64_t o0, int64_t o1, int64_t t0,
                              int64_t t1, float* y);
/// Weight transform of one block of mr output channels (mr <= 16): packed[(c*9 + k)*mr + i] = tap k of the
/// 3x3 kernel (o0 + i, c), as GemmPackAFn packs the rows of a (O x 9C) matrix; writes U_xi = (G g G^T)_xi to
/// u[xi*xi_stride + c*mr + i], the A panel of row block o0 / mr.
using WinoWeightFn = void (*)(const float* packed, int64_t C, int mr, float* u, int64_t xi_stride);
/// Gradient transform (the output transform's adjoint) of output channels [o0, o1) and tiles [t0, t1):
/// GY_xi(o, t) = (A Y A^T)_xi of the tile's 2 x 2 values Y of gy (B, O, OH, OW) (zero past OH, OW), written
/// to out[xi*xi_stride + o*o_stride + t - tbase].
using WinoGradFn = void (*)(const WinoGeom& g, const float* gy, int64_t o0, int64_t o1, int64_t t0,
                            int64_t t1, int64_t tbase, float* out, int64_t o_stride, int64_t xi_stride);
struct WinogradFns {
  WinoInputFn input = nullptr;  // null where the ISA has none (convolutions then never take Winograd)
  WinoOutputFn output = nullptr;
  WinoWeightFn weights = nullptr;
  WinoGradFn grad = nullptr;
};

/// Largest tile height of any micro-kernel (sizes the row-variant tables below).
constexpr int kMaxUkernelRows = 16;

struct GemmUkernel {
  int mr = 0, nr = 0;
  int64_t mc = 0, kc = 0, nc = 0;  // cache blocking, mc % mr == 0 and nc % nr == 0
  GemmUkernelFn fn = nullptr;
  GemmPackAFn pack_a = nullptr;
  GemmPackAFlippedFn pack_a_flipped = nullptr;
  GemmPackBFn pack_b = nullptr;
  GemmPackIm2colFn pack_im2col = nullptr;
  GemmIndirectUkernelFn fn_indirect = nullptr;  // same mr x nr tile as fn
  GemmPackGatherBFn pack_gather_b = nullptr;
  // Optional row-count variants (null when absent): entry r (1 <= r <= mr) computes only r rows of the tile
  // from the same mr-wide packed A panels, so a partial last row block needs no padding rows and no staging
  // tile.
  GemmUkernelFn fn_rows[kMaxUkernelRows + 1] = {};
  GemmIndirectUkernelFn fn_indirect_rows[kMaxUkernelRows + 1] = {};
  GemmDotFn dot = nullptr;  // null where the ISA has none (sgemm then always packs)
  Isa isa{};                // the ISA whose table holds it (its ConvUkernels: conv_ukernels(isa))
};

/// The convolution kernels of one ISA that are not the GEMM itself (null where the ISA has none). They work
/// on the same tiles as that ISA's GemmUkernel.
struct ConvUkernels {
  // Backward weight on rows read in place, for 16, 32 and 64 columns (nv = 1, 2, 4 groups of 16).
  ConvRowsUkernel rows[3] = {};
  // Winograd F(2x2, 3x3) transforms for packed B panels 32 tiles wide (the AVX-512 14 x 32 tile).
  WinogradFns wino;
};

// ---- Fill functions, called once per ISA by dispatch.cpp (only for ISAs this CPU runs) ----

// GEMM micro-kernel, tile and blocking (scalar in gemm.cpp, the others in the ISA files).
void fill_gemm_scalar(GemmUkernel& uk);
void fill_gemm_avx2(GemmUkernel& uk);
void fill_gemm_avx512(GemmUkernel& uk);
// Packing of A and B panels (scalar in ref/pack_scalar.cpp).
void fill_pack_scalar(GemmUkernel& uk);
void fill_pack_avx2(GemmUkernel& uk);
void fill_pack_avx512(GemmUkernel& uk);
// The dot-product GEMM (AVX-512 only).
void fill_gemm_dot_avx512(GemmUkernel& uk);
// Convolution rows (on the GEMM tile's code, in avx512/gemm_avx512.cpp) and Winograd transforms (AVX-512
// only).
void fill_conv_rows_avx512(ConvUkernels& ck);
void fill_winograd_avx512(ConvUkernels& ck);

// KernelTable entries. Elementwise, activation, reduction and softmax-row kernels (ref in
// ref/elementwise_ref.cpp, SIMD in the ISA folders).
void fill_elementwise_ref(KernelTable& t);
void fill_elementwise_avx2(KernelTable& t);
void fill_elementwise_avx512(KernelTable& t);

// The k-smallest row scan of the k-NN searches (topk_scan; ref in ref/elementwise_ref.cpp, AVX-512 beside the
// elementwise kernels, whose compare primitives it shares).
void fill_select_ref(KernelTable& t);
void fill_select_avx512(KernelTable& t);

// Normalisation row kernels (ref in ref/norm_ref.cpp, SIMD in avx2/norm_avx2.cpp and avx512/norm_avx512.cpp).
void fill_norm_ref(KernelTable& t);
void fill_norm_avx2(KernelTable& t);
void fill_norm_avx512(KernelTable& t);

}  // namespace kg::kernels_detail
