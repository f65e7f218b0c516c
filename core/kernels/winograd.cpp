// Winograd F(2x2, 3x3) convolution driver (see winograd.h). Per chunk of tiles: the input transform writes
// V_xi straight into packed B panels (32 tiles wide, depth = input channels), the ISA's micro-kernel runs the
// 16 GEMMs M_xi = U_xi * V_xi against the transformed weights U (packed as A panels once per call), and the
// output transform turns each tile's 16 values of M into its 2 x 2 outputs. Many chunks: each thread takes
// whole chunks, with V and M in its own L2-sized buffers. Few (small images): the chunk's three phases each
// run in parallel (channels, then (xi, row block) pairs, then output channels). Either way every output is
// computed by the same operations in the same order, so the result does not depend on the thread count or the
// schedule.
#include "core/kernels/winograd.h"

#include <algorithm>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>

#include "core/check.h"
#include "core/kernels/gemm.h"
#include "core/kernels/tuning.h"
#include "core/kernels/workspace.h"
#include "core/parallel.h"

namespace kg::kernels_detail {
namespace {

// The Winograd transforms of the micro-kernel's ISA.
const WinogradFns& wino_of(const GemmUkernel& uk) { return conv_ukernels(uk.isa).wino; }

constexpr int kXi = 16;     // transformed values per tile
constexpr int kPanel = 32;  // tiles per packed B panel (the transforms' layout; the micro-kernel's nr)
constexpr int64_t kXiPad =
    32;  // floats between consecutive U_xi, V_xi and M_xi beyond their sizes (64-byte aligned)
// Depth block of the GEMMs: an MR x kKc A sub-panel stays in L1 while the chunk's B panels stream from L2.
constexpr int64_t kKc = 384;
// The chunked schedule (threads take whole chunks, each re-reading all of U): only while U fits in L2 next to
// one thread's V and M of a chunk (kChunkBytes).
constexpr int64_t kChunkedMaxWeightBytes = int64_t{512} << 10;
constexpr int64_t kChunkBytes = int64_t{1} << 20;
// The phase-parallel schedule (threads share a chunk; U is streamed once per chunk): each V_xi of the chunk,
// which one thread's GEMMs of that xi re-read for every row block, at most 1.5 MiB (sized for the Intel VM's
// 2 MiB L2; on the issues' Zen 5, 1 MiB L2, 768 KiB measured no better: docs/benchmarks.md); at most
// kSharedMaxBytes of V and M.
constexpr int64_t kSharedVxiBytes = int64_t{3} << 19;
constexpr int64_t kSharedMaxBytes = int64_t{32} << 20;
// Fewest input and output channels for which the GEMMs outweigh the transforms (measured: docs/kernels.md).
constexpr int64_t kMinChannels = 32;
// Fewest tiles (over the batch): with fewer the GEMMs are too narrow and the padding of the last panel and of
// an odd output height weighs too much (docs/kernels.md, "Winograd thresholds").
constexpr int64_t kMinTiles = 96;
// Least work, tiles x C x O: below, the fixed costs (the weight transform, three or four parallel regions)
// outweigh the GEMMs' saving (docs/kernels.md, "Winograd thresholds").
constexpr int64_t kMinWork = int64_t{1} << 20;
// Backward weight, shared chunks: V and GY of one chunk of tiles (the GEMMs' depth), in L3.
constexpr int64_t kGradChunkBytes = int64_t{16} << 20;
// Backward weight in slices of the tiles (one thread each, with a W of its own; for small W): V and GY of one
// chunk in L2, up to kGradMaxSlices slices.
constexpr int64_t kGradSliceChunkBytes = int64_t{1} << 20;
constexpr int64_t kGradSliceMaxWeightBytes = int64_t{1} << 20;
constexpr int64_t kGradMaxSlices = 8;
// Fewest channels each way and tiles for the backward weight: below, packing V and GY (transposed: the GEMMs
// run over the tiles) and the transforms cost about as much as the GEMMs save (docs/kernels.md, "Winograd
// thresholds").
constexpr int64_t kGradMinChannels = 128;
constexpr int64_t kGradMinTiles = 256;

// Floats between consecutive U_xi: their size plus kXiPad (at 512 channels they were exactly 1 MiB apart, so
// the weight transform's 16 stores per channel all fell into one L1 set; docs/kernels.md, "Winograd
// thresholds").
int64_t u_xi_stride(int64_t nob, int64_t C, int64_t MR) { return nob * C * MR + kXiPad; }

// U_xi(o, c) = (G g G^T)_xi of g = the 3x3 kernel of (o, c) into A panels: up[((xi * nob + o / MR) * C + c) *
// MR + o % MR], rows o >= O zero. Each row block is first packed as rows of the (O x 9C) matrix w (or its
// flipped transpose) by the ISA's transposing packers, which puts the 3x3 kernels of MR output channels in
// adjacent lanes.
void transform_weights(float* up, const float* w, bool flipped, const Conv2dShape& s, const GemmUkernel& uk,
                       int64_t nob) {
  const int64_t C = s.C, O = s.O, MR = uk.mr, depth = 9 * C;
  parallel_for(0, nob, 1, [&](int64_t b0, int64_t b1) {
    float* packed = workspace(WorkspaceSlot::conv_wflip, static_cast<size_t>(MR * depth));
    for (int64_t blk = b0; blk < b1; ++blk) {
      const int64_t o0 = blk * MR, rows = std::min(MR, O - o0);
      if (flipped)
        uk.pack_a_flipped(packed, w, O, 9, o0, rows, 0, depth, uk.mr);
      else
        uk.pack_a(packed, w, depth, false, o0, rows, 0, depth, uk.mr);
      wino_of(uk).weights(packed, C, uk.mr, up + blk * C * MR, u_xi_stride(nob, C, MR));
    }
  });
}

WinoGeom geom_of(const Conv2dShape& s) {
  WinoGeom g;
  g.B = s.B, g.C = s.C, g.H = s.H, g.W = s.W, g.O = s.O, g.OH = s.OH(), g.OW = s.OW();
  g.pad_h = s.pad_h, g.pad_w = s.pad_w, g.TY = (g.OH + 1) / 2, g.TX = (g.OW + 1) / 2;
  return g;
}
int64_t tile_count(const WinoGeom& g) { return g.B * g.TY * g.TX; }

// gw(o, c) = G^T W(o, c) G of the 4 x 4 values W_xi(o, c) = w[xi*xi_stride + o*C + c], G^T = [1 1/2 1/2 0; 0
// 1/2 -1/2 0; 0 1/2 1/2 1]: the adjoint of the weight transform. Blocks of 16 channels: 16 contiguous loads
// per xi, and the block's 16 x 9 results are one contiguous stretch of gw (element by element over 16 planes
// 1 MiB apart, this was 39 % of a 512->512 15x20 backward weight).
void untransform_weight_grad(float* gw, const float* w, int64_t xi_stride, const Conv2dShape& s) {
  constexpr int64_t kBlock = 16;
  parallel_for(0, s.O, 1, [&](int64_t o0, int64_t o1) {
    for (int64_t o = o0; o < o1; ++o)
      for (int64_t c0 = 0; c0 < s.C; c0 += kBlock) {
        const int64_t n = std::min(kBlock, s.C - c0);
        float u[kXi][kBlock], out[9][kBlock];
        for (int xi = 0; xi < kXi; ++xi)
          std::memcpy(u[xi], w + xi * xi_stride + o * s.C + c0, sizeof(float) * n);
        for (int64_t l = 0; l < n; ++l) {
          float r[3][4];  // G^T U
          for (int j = 0; j < 4; ++j) {
            r[0][j] = u[j][l] + 0.5f * (u[4 + j][l] + u[8 + j][l]);
            r[1][j] = 0.5f * (u[4 + j][l] - u[8 + j][l]);
            r[2][j] = 0.5f * (u[4 + j][l] + u[8 + j][l]) + u[12 + j][l];
          }
          for (int k = 0; k < 3; ++k) {  // (G^T U) G
            out[k * 3 + 0][l] = r[k][0] + 0.5f * (r[k][1] + r[k][2]);
            out[k * 3 + 1][l] = 0.5f * (r[k][1] - r[k][2]);
            out[k * 3 + 2][l] = 0.5f * (r[k][1] + r[k][2]) + r[k][3];
          }
        }
        float* dst = gw + (o * s.C + c0) * 9;
        for (int64_t l = 0; l < n; ++l)
          for (int k = 0; k < 9; ++k) dst[l * 9 + k] = out[k][l];
      }
  });
}

struct Plan {
  WinoGeom g;
  int MR = 0;
  int64_t nob = 0, opad = 0, tiles = 0;
  int64_t chunk = 0, panels = 0;                     // tiles per chunk, panels of 32 tiles per chunk
  int64_t v_xi = 0, v_block = 0, m_xi = 0, ldm = 0;  // strides of V and M
  size_t v_size = 0, m_size = 0;
};

// GEMM items [i0, i1) of a chunk with np panels: item = (xi, row block); M_xi rows of the block over all
// panels.
void chunk_gemm(const Plan& p, const GemmUkernel& uk, const float* up, const float* v, float* m, int64_t np,
                int64_t i0, int64_t i1) {
  const int64_t C = p.g.C;
  for (int64_t item = i0; item < i1; ++item) {
    const int64_t xi = item / p.nob, blk = item - xi * p.nob;
    const float* a = up + xi * u_xi_stride(p.nob, C, p.MR) + blk * C * p.MR;
    float* mrow = m + xi * p.m_xi + blk * p.MR * p.ldm;
    for (int64_t pc = 0; pc < C; pc += kKc) {
      const int64_t kc = std::min(kKc, C - pc);
      for (int64_t j = 0; j < np; ++j)
        uk.fn(kc, a + pc * p.MR, v + xi * p.v_xi + j * p.v_block + pc * kPanel, mrow + j * kPanel, p.ldm, 1.f,
              pc == 0 ? 0.f : 1.f);
    }
  }
}

// Lanes of the chunk's last panel past its tiles: zero, so the GEMM's unused columns hold no denormals.
void zero_tail(const Plan& p, float* v, int64_t n) {
  if (n % kPanel == 0) return;
  const int64_t j = n / kPanel, lane = n % kPanel;
  for (int xi = 0; xi < kXi; ++xi)
    for (int64_t c = 0; c < p.g.C; ++c) {
      float* dst = v + xi * p.v_xi + j * p.v_block + c * kPanel;
      std::fill(dst + lane, dst + kPanel, 0.f);
    }
}

}  // namespace

bool winograd_applies(const Conv2dShape& s, const GemmUkernel& uk) {
  const int64_t tiles = tile_count(geom_of(s));
  const int64_t chunk_tiles = kernel_tuning().winograd_chunk_tiles;
  return kernel_tuning().conv_winograd && wino_of(uk).input && wino_of(uk).output && wino_of(uk).weights &&
         wino_of(uk).grad && uk.mr <= 16 && uk.nr == kPanel && s.KH == 3 && s.KW == 3 && s.stride_h == 1 &&
         s.stride_w == 1 && s.dil_h == 1 && s.dil_w == 1 && s.pad_h <= 2 && s.pad_w <= 2 &&
         s.C >= kMinChannels && s.O >= kMinChannels &&
         (chunk_tiles > 0 || (tiles >= kMinTiles && tiles * s.C * s.O >= kMinWork));
}

void conv2d_winograd(float* y, const float* x, const float* w, bool flipped, const float* bias,
                     const Conv2dShape& s, const GemmUkernel& uk) {
  KG_CHECK(winograd_applies(s, uk), "conv2d_winograd: shape or ISA not supported");
  Plan p;
  p.g = geom_of(s);
  p.MR = uk.mr;
  p.nob = (s.O + p.MR - 1) / p.MR;
  p.opad = p.nob * p.MR;
  p.tiles = tile_count(p.g);
  const int nt = num_threads();
  const int64_t per_tile_bytes = kXi * (s.C + p.opad) * 4, u_bytes = kXi * p.opad * s.C * 4;
  const int64_t small_chunk = std::max<int64_t>(kPanel, kChunkBytes / per_tile_bytes / kPanel * kPanel);
  bool chunked = u_bytes <= kChunkedMaxWeightBytes && (p.tiles + small_chunk - 1) / small_chunk >= 4 * nt;
  int64_t chunk = small_chunk;
  if (kernel_tuning().winograd_chunk_tiles > 0) {
    chunked = p.tiles > kernel_tuning().winograd_chunk_tiles;
    chunk = kernel_tuning().winograd_chunk_tiles;
  } else if (!chunked) {
    chunk =
        std::max<int64_t>(kPanel, std::min(kSharedVxiBytes / (4 * s.C), kSharedMaxBytes / per_tile_bytes));
    // As few chunks as that allows, of equal size (U is streamed once per chunk).
    const int64_t n = (p.tiles + chunk - 1) / chunk;
    chunk = round_up((p.tiles + n - 1) / n, kPanel);
  }
  p.chunk = std::min(chunk, round_up(p.tiles, kPanel));
  p.panels = p.chunk / kPanel;
  p.v_block = s.C * kPanel;
  // One cache line pair between consecutive V_xi (and M_xi): at 64 channels and 96 tiles they were exactly
  // 24 KiB apart, so the input transform's 16 stores per tile group all fell into one L1 set (an in-cache
  // transform benchmark: 5.1 -> 3.6 ns per tile and channel).
  p.v_xi = p.panels * p.v_block + kXiPad;
  p.ldm = p.chunk;
  p.m_xi = p.opad * p.ldm + kXiPad;
  p.v_size = static_cast<size_t>(kXi * p.v_xi);
  p.m_size = static_cast<size_t>(kXi * p.m_xi);

  float* up = workspace(WorkspaceSlot::conv_w, static_cast<size_t>(kXi * u_xi_stride(p.nob, s.C, p.MR)));
  transform_weights(up, w, flipped, s, uk, p.nob);
  const int64_t nchunks = (p.tiles + p.chunk - 1) / p.chunk;
  const auto tiles_of = [&](int64_t k) { return std::min(p.chunk, p.tiles - k * p.chunk); };
  if (chunked) {
    parallel_for(0, nchunks, 1, [&](int64_t k0, int64_t k1) {
      float* v = workspace(WorkspaceSlot::conv_col, p.v_size);
      float* m = workspace(WorkspaceSlot::conv_acc, p.m_size);
      for (int64_t k = k0; k < k1; ++k) {
        const int64_t t0 = k * p.chunk, n = tiles_of(k), np = (n + kPanel - 1) / kPanel;
        wino_of(uk).input(p.g, x, 0, s.C, t0, t0 + n, t0, v, kPanel, p.v_xi, p.v_block);
        zero_tail(p, v, n);
        chunk_gemm(p, uk, up, v, m, np, 0, kXi * p.nob);
        wino_of(uk).output(p.g, m, p.m_xi, p.ldm, t0, bias, 0, s.O, t0, t0 + n, y);
      }
    });
    return;
  }
  float* v = workspace(WorkspaceSlot::conv_col, p.v_size);
  float* m = workspace(WorkspaceSlot::conv_acc, p.m_size);
  for (int64_t k = 0; k < nchunks; ++k) {
    const int64_t t0 = k * p.chunk, n = tiles_of(k), np = (n + kPanel - 1) / kPanel;
    parallel_for(0, s.C, 1, [&](int64_t c0, int64_t c1) {
      wino_of(uk).input(p.g, x, c0, c1, t0, t0 + n, t0, v, kPanel, p.v_xi, p.v_block);
    });
    zero_tail(p, v, n);
    parallel_for(0, kXi * p.nob, 1, [&](int64_t i0, int64_t i1) { chunk_gemm(p, uk, up, v, m, np, i0, i1); });
    parallel_for(0, s.O, 1, [&](int64_t o0, int64_t o1) {
      wino_of(uk).output(p.g, m, p.m_xi, p.ldm, t0, bias, o0, o1, t0, t0 + n, y);
    });
  }
}

bool winograd_backward_weight_applies(const Conv2dShape& s, const GemmUkernel& uk) {
  const int64_t tiles = tile_count(geom_of(s));
  return winograd_applies(s, uk) && (kernel_tuning().winograd_chunk_tiles > 0 ||
                                     (std::min(s.C, s.O) >= kGradMinChannels && tiles >= kGradMinTiles));
}

void conv2d_winograd_backward_weight(float* gw, const float* gy, const float* x, const Conv2dShape& s,
                                     const GemmUkernel& uk) {
  KG_CHECK(winograd_backward_weight_applies(s, uk),
           "conv2d_winograd_backward_weight: shape or ISA not supported");
  const WinoGeom g = geom_of(s);
  // W_xi planes kXiPad floats further apart than their size (at 512 channels 1 MiB apart: one L1 set).
  const int64_t tiles = tile_count(g), w_xi = s.O * s.C + kXiPad, w_size = kXi * w_xi;
  // W_xi (O x C) += GY_xi (O x n) * V_xi^T over chunks of n tiles (the GEMMs' depth), V and GY in plain rows
  // of ld floats over the chunk's tiles. Chunk sizes and slices depend on the shape alone, so the sums' order
  // (chunk after chunk, each in the GEMM's depth order, then the slices in order) does too.
  const auto accumulate = [&](float* v, float* gt, int64_t ld, int64_t t0, int64_t n, float* wt, bool first,
                              bool parallel) {
    const auto transforms = [&](int64_t k0, int64_t k1) {  // input channels, then output channels
      if (k0 < s.C) wino_of(uk).input(g, x, k0, std::min(k1, s.C), t0, t0 + n, t0, v, ld, s.C * ld, kPanel);
      if (k1 > s.C)
        wino_of(uk).grad(g, gy, std::max(k0, s.C) - s.C, k1 - s.C, t0, t0 + n, t0, gt, ld, s.O * ld);
    };
    const auto gemms = [&](int64_t x0, int64_t x1) {
      for (int64_t xi = x0; xi < x1; ++xi) {
        const MatrixASource a(gt + xi * s.O * ld, ld, false, uk.pack_a);
        const MatrixBSource b(v + xi * s.C * ld, ld, true, uk.pack_b);
        gemm_driver(uk, s.O, s.C, n, 1.f, a, b, first ? 0.f : 1.f, wt + xi * w_xi, s.C, false);
      }
    };
    if (parallel) {
      parallel_for(0, s.C + s.O, 1, transforms);
      parallel_for(0, kXi, 1, gemms);
    } else {
      transforms(0, s.C + s.O);
      gemms(0, kXi);
    }
  };
  float* wt = nullptr;
  const int64_t slice_chunk =
      kernel_tuning().winograd_chunk_tiles > 0
          ? kernel_tuning().winograd_chunk_tiles
          : std::max<int64_t>(64, kGradSliceChunkBytes / (kXi * (s.C + s.O) * 4) / 16 * 16);
  const int64_t slices = std::min<int64_t>(kGradMaxSlices, tiles / (4 * slice_chunk));
  if (w_size * 4 <= kGradSliceMaxWeightBytes && slices >= 2) {
    // Slices of the tiles, one thread each, every chunk in that thread's L2: per-slice sums W_k, added in
    // order.
    const int64_t per_slice = (tiles + slices - 1) / slices;
    float* wk = workspace(WorkspaceSlot::conv_w, static_cast<size_t>(slices * w_size));
    parallel_for(0, slices, 1, [&](int64_t k0, int64_t k1) {
      float* v = workspace(WorkspaceSlot::conv_col, static_cast<size_t>(kXi * s.C * slice_chunk));
      float* gt = workspace(WorkspaceSlot::conv_acc, static_cast<size_t>(kXi * s.O * slice_chunk));
      for (int64_t k = k0; k < k1; ++k) {
        const int64_t end = std::min(tiles, (k + 1) * per_slice);
        for (int64_t t0 = k * per_slice; t0 < end; t0 += slice_chunk)
          accumulate(v, gt, slice_chunk, t0, std::min(slice_chunk, end - t0), wk + k * w_size,
                     t0 == k * per_slice, false);
      }
    });
    run_elementwise(w_size, [&](int64_t i0, int64_t i1) {
      for (int64_t k = 1; k < slices; ++k)
        for (int64_t i = i0; i < i1; ++i) wk[i] += wk[k * w_size + i];
    });
    wt = wk;
  } else {
    // Shared chunks: both transforms split over the channels, then the 16 GEMMs over the threads.
    int64_t chunk = kernel_tuning().winograd_chunk_tiles > 0
                        ? kernel_tuning().winograd_chunk_tiles
                        : kGradChunkBytes / (kXi * (s.C + s.O) * 4) / 16 * 16;
    chunk = std::min(std::max<int64_t>(chunk, 64), round_up(tiles, 16));
    float* v = workspace(WorkspaceSlot::conv_col, static_cast<size_t>(kXi * s.C * chunk));
    float* gt = workspace(WorkspaceSlot::conv_acc, static_cast<size_t>(kXi * s.O * chunk));
    wt = workspace(WorkspaceSlot::conv_w, static_cast<size_t>(w_size));
    for (int64_t t0 = 0; t0 < tiles; t0 += chunk)
      accumulate(v, gt, chunk, t0, std::min(chunk, tiles - t0), wt, t0 == 0, true);
  }
  untransform_weight_grad(gw, wt, w_xi, s);
}

}  // namespace kg::kernels_detail
