// Convolution on the blocked GEMM driver (see conv.h for the algorithm). The ISA follows kernels()
// (detected_isa, KG_ISA) through gemm_ukernel(); packing is the ISA's implicit-im2col packer.
#include "core/kernels/conv.h"

#include <algorithm>
#include <cstdint>
#include <cstring>
#include <vector>

#include "core/check.h"
#include "core/kernels/gemm.h"
#include "core/kernels/kernels.h"
#include "core/kernels/tuning.h"
#include "core/kernels/winograd.h"
#include "core/kernels/workspace.h"
#include "core/parallel.h"

namespace kg {
using kernels_detail::GemmUkernel;
using kernels_detail::workspace;
using kernels_detail::WorkspaceSlot;

namespace {

const GemmUkernel& conv_ukernel(Isa isa) {
  KG_CHECK(isa_supported(isa), "conv2d: ISA ", isa_name(isa), " is not supported by this CPU or build");
  return kernels_detail::gemm_ukernel(isa);
}

kernels_detail::Im2colGeom geom_of(const Conv2dShape& s, const float* x_image, bool ones_row) {
  kernels_detail::Im2colGeom g;
  g.x = x_image;
  g.C = s.C;
  g.H = s.H;
  g.W = s.W;
  g.KH = s.KH;
  g.KW = s.KW;
  g.stride_h = s.stride_h;
  g.stride_w = s.stride_w;
  g.pad_h = s.pad_h;
  g.pad_w = s.pad_w;
  g.dil_h = s.dil_h;
  g.dil_w = s.dil_w;
  g.OH = s.OH();
  g.OW = s.OW();
  g.ones_row = ones_row;
  return g;
}

// Copies n consecutive images (C, H, W) into the zero-padded (n, C, H + 2 pad_h, Wp) buffer xp, parallel over
// their channels: each row is pad_w zeros, the W values, then Wp - W - pad_w zeros.
void pad_images(float* xp, const float* xb, int64_t n, const Conv2dShape& s, int64_t Wp) {
  const int64_t Hp = s.H + 2 * s.pad_h, plane = Hp * Wp;
  parallel_for(0, n * s.C, 1, [&](int64_t c0, int64_t c1) {
    for (int64_t c = c0; c < c1; ++c) {
      float* dst = xp + c * plane;
      std::fill(dst, dst + s.pad_h * Wp, 0.f);
      for (int64_t h = 0; h < s.H; ++h) {
        float* row = dst + (s.pad_h + h) * Wp;
        std::fill(row, row + s.pad_w, 0.f);
        std::memcpy(row + s.pad_w, xb + (c * s.H + h) * s.W, sizeof(float) * s.W);
        std::fill(row + s.pad_w + s.W, row + Wp, 0.f);
      }
      std::fill(dst + (s.pad_h + s.H) * Wp, dst + plane, 0.f);
    }
  });
}

// The same padding into row-interleaved order (H + 2 pad_h, C, W + 2 pad_w): padded row hp of channel c
// starts at (hp * C + c) * Wp. Parallel over padded rows.
void pad_image_rows(float* xp, const float* xb, const Conv2dShape& s) {
  const int64_t Hp = s.H + 2 * s.pad_h, Wp = s.W + 2 * s.pad_w;
  parallel_for(0, Hp, 1, [&](int64_t h0, int64_t h1) {
    for (int64_t hp = h0; hp < h1; ++hp) {
      float* dst = xp + hp * s.C * Wp;
      const int64_t h = hp - s.pad_h;
      if (h < 0 || h >= s.H) {
        std::fill(dst, dst + s.C * Wp, 0.f);
        continue;
      }
      for (int64_t c = 0; c < s.C; ++c) {
        float* row = dst + c * Wp;
        std::fill(row, row + s.pad_w, 0.f);
        std::memcpy(row + s.pad_w, xb + (c * s.H + h) * s.W, sizeof(float) * s.W);
        std::fill(row + s.pad_w + s.W, row + Wp, 0.f);
      }
    }
  });
}

// Offset of depth row k = (c, kh, kw) from a tile's base, in a padded copy whose channels are c_stride floats
// apart and whose padded rows are row_stride floats apart: c * c_stride + kh * dh * row_stride + kw * dw.
// Padded with zero entries, because the indirect micro-kernels read ahead (kIndirectReadAhead, kernel_abi.h).
std::vector<int64_t> depth_offsets(const Conv2dShape& s, int64_t c_stride, int64_t row_stride) {
  std::vector<int64_t> off(static_cast<size_t>(s.C * s.KH * s.KW + kernels_detail::kIndirectReadAhead), 0);
  for (int64_t c = 0; c < s.C; ++c)
    for (int64_t kh = 0; kh < s.KH; ++kh)
      for (int64_t kw = 0; kw < s.KW; ++kw)
        off[static_cast<size_t>((c * s.KH + kh) * s.KW + kw)] =
            c * c_stride + kh * s.dil_h * row_stride + kw * s.dil_w;
  return off;
}

// Stride-1 convolutions whose output rows are at least about one tile wide run as a direct convolution: the
// input is copied once into a zero-padded buffer, after which row k = (c, kh, kw) of the im2col matrix, for a
// tile of NR consecutive outputs of one output row, is simply NR consecutive floats of that buffer at a fixed
// offset. The indirect micro-kernel reads them in place, so the B operand is never packed (packing it cost
// about as much as the FMAs at O = 64). Depth block of the direct path (docs/kernels.md, "Direct convolution
// thresholds").
constexpr int64_t kDirectKc = 384;
// Largest weight tensor the direct path takes: beyond, the implicit GEMM's packing pays (docs/kernels.md,
// "Direct convolution thresholds").
constexpr int64_t kDirectMaxWeightBytes = int64_t{1} << 20;

// Sizes shared by the two paths that read B in place (direct and grid). Wp, plane, xp_size and padded_buffer
// are the direct path's padded layout; the grid path lays out its rows itself (grid_row_width).
struct InPlaceGeom {
  int MR, NR;
  int64_t OH, OW, pixels, ckk, Wp, plane, opad, kc_block;
  // The padded copy (C planes) plus slack: the last tile reads up to NR floats past its row.
  size_t xp_size;
  InPlaceGeom(const Conv2dShape& s, const GemmUkernel& uk)
      : MR(uk.mr),
        NR(uk.nr),
        OH(s.OH()),
        OW(s.OW()),
        pixels(OH * OW),
        ckk(s.C * s.KH * s.KW),
        Wp(s.W + 2 * s.pad_w),
        plane((s.H + 2 * s.pad_h) * Wp),
        opad((s.O + MR - 1) / MR * MR),
        kc_block(std::min<int64_t>(kDirectKc, ckk)),
        xp_size(static_cast<size_t>(s.C * plane + 2 * NR + Wp)) {}
  // The padded buffer (workspace conv_col) with its slack zeroed; the C planes are the caller's to fill.
  float* padded_buffer(const Conv2dShape& s) const {
    float* xp = workspace(WorkspaceSlot::conv_col, xp_size);
    std::fill(xp + s.C * plane, xp + xp_size, 0.f);
    return xp;
  }
};

bool use_direct(const Conv2dShape& s, const GemmUkernel& uk) {
  if (s.stride_h != 1 || s.stride_w != 1 || !uk.fn_indirect) return false;
  // Each tile reads every packed weight: with more than fit in L2 the weights stream from memory once per
  // tile.
  if (s.O * s.C * s.KH * s.KW * 4 > kDirectMaxWeightBytes) return false;
  const int64_t ow = s.OW(), tiles = (ow + uk.nr - 1) / uk.nr;
  return tiles * uk.nr * 4 <= ow * 5;  // at most 20% of the tile columns wasted
}

void conv2d_forward_direct(float* y, const float* x, const kernels_detail::GemmASource& wa, const float* bias,
                           const Conv2dShape& s, const GemmUkernel& uk) {
  const InPlaceGeom g(s, uk);
  // Named copies, not a structured binding: lambdas may capture these (clang before 16 cannot capture
  // bindings).
  const int MR = g.MR, NR = g.NR;
  const int64_t OH = g.OH, OW = g.OW, pixels = g.pixels, ckk = g.ckk, Wp = g.Wp, opad = g.opad,
                kc_block = g.kc_block;
  const int64_t tiles_w = (OW + NR - 1) / NR, tiles = OH * tiles_w;
  float* xp = g.padded_buffer(s);
  float* pa = workspace(WorkspaceSlot::conv_w, static_cast<size_t>(opad * ckk));
  const std::vector<int64_t> off = depth_offsets(s, Wp, s.C * Wp);
  std::vector<float> bias_pad;
  if (bias) {
    bias_pad.assign(static_cast<size_t>(opad), 0.f);
    std::copy(bias, bias + s.O, bias_pad.begin());
  }
  // Weights packed once per call, block by depth block: block pc holds opad x kc at pa + pc * opad.
  for (int64_t pc = 0; pc < ckk; pc += kc_block)
    wa.pack(pa + pc * opad, 0, s.O, pc, std::min(kc_block, ckk - pc), MR);
  for (int64_t b = 0; b < s.B; ++b) {
    const float* xb = x + b * s.C * s.H * s.W;
    float* yb = y + b * s.O * pixels;
    pad_image_rows(xp, xb, s);
    parallel_for(0, tiles, 1, [&](int64_t t0, int64_t t1) {
      alignas(64) float tmp[32 * 64];
      for (int64_t t = t0; t < t1; ++t) {
        const int64_t oh = t / tiles_w, ow0 = (t - oh * tiles_w) * NR;
        const int64_t nr = std::min<int64_t>(NR, OW - ow0);
        const float* base = xp + oh * s.C * Wp + ow0;
        float* ct = yb + oh * OW + ow0;
        if (nr == NR) {
          for (int64_t pc = 0; pc < ckk; pc += kc_block) {
            const int64_t kc = std::min(kc_block, ckk - pc);
            const float* ablk = pa + pc * opad;
            for (int64_t ir = 0; ir < s.O; ir += MR) {
              const float* bi = bias && pc == 0 ? bias_pad.data() + ir : nullptr;
              if (ir + MR <= s.O) {
                uk.fn_indirect(kc, ablk + ir * kc, base, off.data() + pc, ct + ir * pixels, pixels, bi,
                               pc > 0);
              } else if (uk.fn_indirect_rows[s.O - ir]) {
                // Last, partial block of output channels: only its rows are computed, straight into y.
                uk.fn_indirect_rows[s.O - ir](kc, ablk + ir * kc, base, off.data() + pc, ct + ir * pixels,
                                              pixels, bi, pc > 0);
              } else {
                // Last, partial block of output channels: through tmp, rows beyond O dropped.
                const int64_t rows = s.O - ir;
                if (pc > 0)
                  for (int64_t i = 0; i < rows; ++i)
                    std::memcpy(tmp + i * NR, ct + (ir + i) * pixels, sizeof(float) * NR);
                uk.fn_indirect(kc, ablk + ir * kc, base, off.data() + pc, tmp, NR, bi, pc > 0);
                for (int64_t i = 0; i < rows; ++i)
                  std::memcpy(ct + (ir + i) * pixels, tmp + i * NR, sizeof(float) * NR);
              }
            }
          }
        } else {
          // Partial tile at the end of a row: accumulate each channel block over all depth blocks in tmp.
          for (int64_t ir = 0; ir < s.O; ir += MR) {
            for (int64_t pc = 0; pc < ckk; pc += kc_block) {
              const int64_t kc = std::min(kc_block, ckk - pc);
              const float* bi = bias && pc == 0 ? bias_pad.data() + ir : nullptr;
              uk.fn_indirect(kc, pa + pc * opad + ir * kc, base, off.data() + pc, tmp, NR, bi, pc > 0);
            }
            const int64_t rows = std::min<int64_t>(MR, s.O - ir);
            for (int64_t i = 0; i < rows; ++i)
              std::memcpy(ct + (ir + i) * pixels, tmp + i * NR, sizeof(float) * nr);
          }
        }
      }
    });
  }
}

// Stride-1 convolutions whose output rows are too narrow for row tiles (15x20, 30x40 in the RGB branch at
// 120x160) run on the padded grid instead: in the channel-major padded copy, output (oh, ow) of depth row
// (c, kh, kw) is xp[c*plane + kh*dh*Wp + kw*dw + v] with v = oh*Wp + ow for every ow < Wp, so tiles of NR
// consecutive v span output rows and read B in place like the direct path; columns ow >= OW are computed and
// dropped (Wp - OW = 1 pad column of 21 at 15x20, see grid_row_width), and no im2col panel is packed. The
// loop keeps one channel block's accumulators (MR x OH*Wp per image, in L1/L2) and its A panel (L1) while the
// tiles stream B from L2, so the padded image must be small (kGridMaxImageBytes). Threads take equal shares
// of the (channel block, tile) pairs. Faster than the implicit GEMM for 3x3 layers; 1x1 convolutions (no
// im2col to save) keep the implicit GEMM (measured: docs/kernels.md, "padded grid").
constexpr int64_t kGridMaxImageBytes = int64_t{8} << 20;
// Images of a batch share one grid pass, so that each A panel is packed once for all of them (a training
// batch of 4 packed the 9.4 MB of 512->512 3x3 weights 4 times per call); their padded copies,
// kGridMaxGroupBytes at most together, lie one after another in the buffer; a 5.5 MB image was slower two at
// a time, so the cap keeps it to one (measured: docs/kernels.md, "padded grid").
constexpr int64_t kGridMaxGroupBytes = int64_t{8} << 20;

bool use_grid(const Conv2dShape& s, const GemmUkernel& uk) {
  if (s.stride_h != 1 || s.stride_w != 1 || !uk.fn_indirect || s.KH * s.KW == 1) return false;
  const int64_t Hp = s.H + 2 * s.pad_h, Wp = s.W + 2 * s.pad_w;
  return s.C * Hp * Wp * 4 <= kGridMaxImageBytes;
}

// Width of the grid's rows: W + pad_w when pad_w <= (KW - 1) dw <= 2 pad_w (every "same" convolution), else
// W + 2 pad_w. Then each row's pad_w leading zeros also pad the previous row on the right (the kernel reaches
// at most pad_w past a row's last output, as OW >= W), and the OW <= W + pad_w outputs of a row fit in it.
// One pad column instead of two at 15x20: 15 x 21 grid positions fill 10 tiles of 32 instead of 11.
int64_t grid_row_width(const Conv2dShape& s) {
  const int64_t reach = (s.KW - 1) * s.dil_w;
  return s.pad_w <= reach && reach <= 2 * s.pad_w ? s.W + s.pad_w : s.W + 2 * s.pad_w;
}

void conv2d_forward_grid(float* y, const float* x, const kernels_detail::GemmASource& wa, const float* bias,
                         const Conv2dShape& s, const GemmUkernel& uk) {
  const InPlaceGeom g(s, uk);
  const int MR = g.MR, NR = g.NR;
  const int64_t OH = g.OH, OW = g.OW, pixels = g.pixels, ckk = g.ckk, opad = g.opad, kc_block = g.kc_block;
  const int64_t Wp = grid_row_width(s), plane = (s.H + 2 * s.pad_h) * Wp;
  const int64_t tiles = (OH * Wp + NR - 1) / NR, vpad = tiles * NR, blocks = opad / MR;
  // Reads reach (tiles * NR - 1) + the largest depth offset < C * plane + NR + (KW - 1) dw.
  const int64_t img = s.C * plane, slack = 2 * NR + Wp + (s.KW - 1) * s.dil_w;
  const int64_t group = std::clamp<int64_t>(kGridMaxGroupBytes / (img * 4), 1, s.B);
  float* xp = workspace(WorkspaceSlot::conv_col, static_cast<size_t>(group * img + slack));
  float* acc = workspace(WorkspaceSlot::conv_acc, static_cast<size_t>(group * opad * vpad));
  const std::vector<int64_t> off = depth_offsets(s, plane, Wp);
  std::vector<float> bias_pad(static_cast<size_t>(opad), 0.f);
  if (bias) std::copy(bias, bias + s.O, bias_pad.begin());
  for (int64_t b0 = 0; b0 < s.B; b0 += group) {
    const int64_t ng = std::min(group, s.B - b0),
                  units = ng * tiles;  // unit u: tile u % tiles of image u / tiles
    pad_images(xp, x + b0 * s.C * s.H * s.W, ng, s, Wp);
    std::fill(xp + ng * img, xp + ng * img + slack, 0.f);
    // Work: (channel block, unit) pairs in block-major order, each weighing its block's rows; thread t takes
    // the pairs starting in [t, t+1) * total / nt, so a short last block (512 = 36 x 14 + 8, 256 = 18 x 14 +
    // 4 rows) does not leave a thread idle, as whole blocks per thread did (256: 140 against 116 rows). A
    // block split between two threads has its A panels packed by both.
    const int64_t total = s.O * units;
    const int nt = num_threads();
    const auto locate = [&](int64_t w) -> std::pair<int64_t, int64_t> {  // the first pair starting at >= w
      if (w >= total) return {blocks, 0};
      const int64_t blk = std::min(blocks - 1, w / (MR * units));
      const int64_t rows = std::min<int64_t>(MR, s.O - blk * MR);
      const int64_t u = (w - blk * MR * units + rows - 1) / rows;
      return u >= units ? std::pair<int64_t, int64_t>{blk + 1, 0} : std::pair<int64_t, int64_t>{blk, u};
    };
    parallel_for(0, nt, 1, [&](int64_t t0, int64_t t1) {
      alignas(64) float tmp[32 * 64];
      // The A panel of one (channel block, depth block), packed right before its tiles use it: packing all
      // weights up front wrote them out of the caches and read them back (512->512 3x3: 9.4 MB, 16% of a
      // call).
      float* ap = workspace(WorkspaceSlot::gemm_a, static_cast<size_t>(MR * kc_block));
      for (int64_t t = t0; t < t1; ++t) {
        const auto [blk_begin, u_first] = locate(total * t / nt);
        const auto [blk_end, u_last] = locate(total * (t + 1) / nt);
        for (int64_t blk = blk_begin; blk <= blk_end && blk < blocks; ++blk) {
          const int64_t u_begin = blk == blk_begin ? u_first : 0, u_end = blk == blk_end ? u_last : units;
          if (u_begin >= u_end) continue;
          const int64_t ir = blk * MR, rows = std::min<int64_t>(MR, s.O - ir);
          for (int64_t pc = 0; pc < ckk; pc += kc_block) {
            const int64_t kc = std::min(kc_block, ckk - pc);
            wa.pack(ap, ir, rows, pc, kc, MR);
            const float* bi = pc == 0 ? bias_pad.data() + ir : nullptr;
            for (int64_t u = u_begin; u < u_end; ++u) {
              const int64_t gi = u / tiles, tile = u - gi * tiles;
              const float* base = xp + gi * img + tile * NR;
              float* ct = acc + (gi * opad + ir) * vpad + tile * NR;
              if (rows == MR) {
                uk.fn_indirect(kc, ap, base, off.data() + pc, ct, vpad, bi, pc > 0);
              } else if (uk.fn_indirect_rows[rows]) {
                uk.fn_indirect_rows[rows](kc, ap, base, off.data() + pc, ct, vpad, bi, pc > 0);
              } else {
                if (pc > 0)
                  for (int64_t i = 0; i < rows; ++i)
                    std::memcpy(tmp + i * NR, ct + i * vpad, sizeof(float) * NR);
                uk.fn_indirect(kc, ap, base, off.data() + pc, tmp, NR, bi, pc > 0);
                for (int64_t i = 0; i < rows; ++i)
                  std::memcpy(ct + i * vpad, tmp + i * NR, sizeof(float) * NR);
              }
            }
          }
        }
      }
    });
    // Drop the pad columns: output row oh of channel o is grid row oh's first OW values.
    float* yb = y + b0 * s.O * pixels;
    parallel_for(0, ng * s.O, 1, [&](int64_t r0, int64_t r1) {
      for (int64_t r = r0; r < r1; ++r) {
        const int64_t gi = r / s.O, o = r - gi * s.O;
        for (int64_t oh = 0; oh < OH; ++oh)
          std::memcpy(yb + r * pixels + oh * OW, acc + (gi * opad + o) * vpad + oh * Wp, sizeof(float) * OW);
      }
    });
  }
}

// Whether the forward path of s (direct or grid) packs each weight panel once per call; the implicit GEMM
// re-packs them for every column block of every thread.
bool packs_weights_once(const Conv2dShape& s, const GemmUkernel& uk) {
  return use_direct(s, uk) || use_grid(s, uk);
}

// The forward pass over a weight source: direct, grid or implicit GEMM by shape. A bias on the implicit GEMM
// is folded in as one more depth step, A = [w | bias] (O x ckk+1) against a ones row of B, built from w, the
// plain O x ckk weight matrix the source packs (needed only then).
void conv2d_forward_with(float* y, const float* x, const kernels_detail::GemmASource& wa, const float* w,
                         const float* bias, const Conv2dShape& s, const GemmUkernel& uk) {
  if (use_direct(s, uk)) {
    conv2d_forward_direct(y, x, wa, bias, s, uk);
    return;
  }
  if (use_grid(s, uk)) {
    conv2d_forward_grid(y, x, wa, bias, s, uk);
    return;
  }
  const int64_t ckk = s.C * s.KH * s.KW, pixels = s.OH() * s.OW();
  const auto run = [&](const kernels_detail::GemmASource& a, int64_t k, bool ones_row) {
    for (int64_t b = 0; b < s.B; ++b) {
      const kernels_detail::Im2colBSource bs(geom_of(s, x + b * s.C * s.H * s.W, ones_row), uk.pack_im2col);
      kernels_detail::gemm_driver(uk, s.O, pixels, k, 1.f, a, bs, 0.f, y + b * s.O * pixels, pixels, true);
    }
  };
  if (!bias) {
    run(wa, ckk, false);
    return;
  }
  KG_CHECK(w, "conv2d: a bias on the implicit GEMM needs the plain weight matrix");
  float* wb = workspace(WorkspaceSlot::conv_w, static_cast<size_t>(s.O * (ckk + 1)));
  for (int64_t o = 0; o < s.O; ++o) {
    std::memcpy(wb + o * (ckk + 1), w + o * ckk, sizeof(float) * ckk);
    wb[o * (ckk + 1) + ckk] = bias[o];
  }
  run(kernels_detail::MatrixASource(wb, ckk + 1, false, uk.pack_a), ckk + 1, true);
}

// Backward input at stride 1 is the forward convolution of gy with A'(c, o*KK + t) = w[o][c][KK-1-t] (the
// weights transposed and flipped). This source packs A' panels straight from w: writing a flipped copy first
// and packing that cost 1.3-1.7 ms of a 7.1-7.8 ms 512 -> 512 3x3 backward input at 15x20 (9.4 MB out and
// back).
class FlippedWeightSource final : public kernels_detail::GemmASource {
 public:
  FlippedWeightSource(const float* w, int64_t rows, int64_t kk, kernels_detail::GemmPackAFlippedFn fn)
      : w_(w), rows_(rows), kk_(kk), fn_(fn) {}
  void pack(float* dst, int64_t i0, int64_t mc, int64_t p0, int64_t kc, int mr) const override {
    fn_(dst, w_, rows_, kk_, i0, mc, p0, kc, mr);
  }

 private:
  const float* w_;
  int64_t rows_, kk_;  // rows of A' (the original input channels), kernel taps
  kernels_detail::GemmPackAFlippedFn fn_;
};

}  // namespace

void conv2d_check_shape(const Conv2dShape& s) {
  KG_CHECK(s.B >= 1 && s.C >= 1 && s.H >= 1 && s.W >= 1 && s.O >= 1 && s.KH >= 1 && s.KW >= 1,
           "conv2d: sizes must be >= 1, got B=", s.B, " C=", s.C, " H=", s.H, " W=", s.W, " O=", s.O,
           " KH=", s.KH, " KW=", s.KW);
  KG_CHECK(s.stride_h >= 1 && s.stride_w >= 1 && s.dil_h >= 1 && s.dil_w >= 1 && s.pad_h >= 0 && s.pad_w >= 0,
           "conv2d: expected stride >= 1, dilation >= 1, padding >= 0; got stride=(", s.stride_h, ",",
           s.stride_w, ") dilation=(", s.dil_h, ",", s.dil_w, ") padding=(", s.pad_h, ",", s.pad_w, ")");
  KG_CHECK(s.OH() >= 1 && s.OW() >= 1, "conv2d: empty output for input ", s.H, "x", s.W, " with kernel ",
           s.KH, "x", s.KW, " (padding ", s.pad_h, ",", s.pad_w, ", dilation ", s.dil_h, ",", s.dil_w, ")");
}

void conv2d_forward(float* y, const float* x, const float* w, const float* bias, const Conv2dShape& s) {
  conv2d_forward(y, x, w, bias, s, detected_isa());
}
void conv2d_backward_input(float* gx, const float* gy, const float* w, const Conv2dShape& s) {
  conv2d_backward_input(gx, gy, w, s, detected_isa());
}
void conv2d_backward_weight(float* gw, float* gbias, const float* gy, const float* x, const Conv2dShape& s) {
  conv2d_backward_weight(gw, gbias, gy, x, s, detected_isa());
}

void conv2d_forward(float* y, const float* x, const float* w, const float* bias, const Conv2dShape& s,
                    Isa isa) {
  conv2d_check_shape(s);
  const GemmUkernel& uk = conv_ukernel(isa);
  if (kernels_detail::winograd_applies(s, uk)) {
    kernels_detail::conv2d_winograd(y, x, w, false, bias, s, uk);
    return;
  }
  conv2d_forward_with(y, x, kernels_detail::MatrixASource(w, s.C * s.KH * s.KW, false, uk.pack_a), w, bias, s,
                      uk);
}

void conv2d_backward_input(float* gx, const float* gy, const float* w, const Conv2dShape& s, Isa isa) {
  conv2d_check_shape(s);
  const int64_t OH = s.OH(), OW = s.OW(), KK = s.KH * s.KW, ckk = s.C * KK, pixels = OH * OW;
  const int64_t fpad_h = s.dil_h * (s.KH - 1) - s.pad_h, fpad_w = s.dil_w * (s.KW - 1) - s.pad_w;
  if (s.stride_h == 1 && s.stride_w == 1 && fpad_h >= 0 && fpad_w >= 0) {
    // Stride 1: gx = conv(gy, w') with w'[c][o][kh][kw] = w[o][c][KH-1-kh][KW-1-kw] and padding d(K-1) - p.
    Conv2dShape f;
    f.B = s.B;
    f.C = s.O;
    f.H = OH;
    f.W = OW;
    f.O = s.C;
    f.KH = s.KH;
    f.KW = s.KW;
    f.pad_h = fpad_h;
    f.pad_w = fpad_w;
    f.dil_h = s.dil_h;
    f.dil_w = s.dil_w;
    KG_CHECK(f.OH() == s.H && f.OW() == s.W, "conv2d_backward_input: internal size mismatch");
    const GemmUkernel& uk = conv_ukernel(isa);
    if (kernels_detail::winograd_applies(f, uk)) {
      kernels_detail::conv2d_winograd(gx, gy, w, true, nullptr, f, uk);
      return;
    }
    if (packs_weights_once(f, uk)) {
      // Each A' panel is packed once per call (a few times at most): straight from w.
      conv2d_forward_with(gx, gy, FlippedWeightSource(w, s.C, KK, uk.pack_a_flipped), nullptr, nullptr, f,
                          uk);
      return;
    }
    // The implicit GEMM re-packs A for every column block of every thread (8 times at 512 channels, 60x80):
    // there the flipped copy, written once in parallel and packed by the ISA's transposing pack_a, is faster.
    float* wf = workspace(WorkspaceSlot::conv_wflip, static_cast<size_t>(s.C * s.O * KK));
    // Blocks of 16 input channels: contiguous reads, 16 sequential write streams.
    parallel_for(0, (s.C + 15) / 16, 1, [&](int64_t b0, int64_t b1) {
      for (int64_t c0 = b0 * 16; c0 < std::min(s.C, b1 * 16); c0 += 16) {
        const int64_t c1 = std::min(s.C, c0 + 16);
        for (int64_t o = 0; o < s.O; ++o)
          for (int64_t c = c0; c < c1; ++c) {
            const float* src = w + (o * s.C + c) * KK;
            float* dst = wf + (c * s.O + o) * KK;
            for (int64_t t = 0; t < KK; ++t) dst[KK - 1 - t] = src[t];
          }
      }
    });
    conv2d_forward_with(gx, gy, kernels_detail::MatrixASource(wf, s.O * KK, false, uk.pack_a), wf, nullptr, f,
                        uk);
    return;
  }
  // General stride: col(ckk, n) = w^T gy over chunks of output pixels, then col2im (parallel over channels,
  // which write disjoint planes of gx).
  const GemmUkernel& uk = conv_ukernel(isa);
  // Whole output rows per chunk, so col2im needs no division per element.
  const int64_t rows_per_chunk = std::max<int64_t>(1, std::min<int64_t>(OH, (int64_t(1) << 22) / (ckk * OW)));
  const int64_t chunk = rows_per_chunk * OW;
  float* col = workspace(WorkspaceSlot::conv_col, static_cast<size_t>(ckk * chunk));
  const kernels_detail::MatrixASource as(w, ckk, true, uk.pack_a);
  for (int64_t b = 0; b < s.B; ++b) {
    float* gxb = gx + b * s.C * s.H * s.W;
    std::memset(gxb, 0, sizeof(float) * s.C * s.H * s.W);
    for (int64_t oh0 = 0; oh0 < OH; oh0 += rows_per_chunk) {
      const int64_t rows = std::min(rows_per_chunk, OH - oh0), len = rows * OW;
      const kernels_detail::MatrixBSource bs(gy + b * s.O * pixels + oh0 * OW, pixels, false, uk.pack_b);
      kernels_detail::gemm_driver(uk, ckk, len, s.O, 1.f, as, bs, 0.f, col, len, true);
      parallel_for(0, s.C, 1, [&](int64_t c0, int64_t c1) {
        for (int64_t c = c0; c < c1; ++c) {
          float* plane = gxb + c * s.H * s.W;
          for (int64_t kh = 0; kh < s.KH; ++kh)
            for (int64_t kw = 0; kw < s.KW; ++kw) {
              const float* crow = col + ((c * s.KH + kh) * s.KW + kw) * len;
              // Output columns whose input column iw = ow*sw + shift lies inside the image.
              const int64_t shift = kw * s.dil_w - s.pad_w;
              const int64_t ow_lo = shift >= 0 ? 0 : (-shift + s.stride_w - 1) / s.stride_w;
              const int64_t ow_hi =
                  std::min<int64_t>(OW, s.W - shift > 0 ? (s.W - shift + s.stride_w - 1) / s.stride_w : 0);
              for (int64_t r = 0; r < rows; ++r) {
                const int64_t ih = (oh0 + r) * s.stride_h - s.pad_h + kh * s.dil_h;
                if (ih < 0 || ih >= s.H) continue;
                float* prow = plane + ih * s.W;
                const float* src = crow + r * OW;
                for (int64_t ow = ow_lo; ow < ow_hi; ++ow) prow[ow * s.stride_w + shift] += src[ow];
              }
            }
        }
      });
    }
  }
}

namespace {

// Backward weight of a stride-1 convolution with at most 64 output channels, on a micro-kernel that reads the
// im2col rows in place: gw^T (ckk x O) = col (ckk x pixels) * gy^T. Row k = (c, kh, kw) of col is a stretch
// of the zero-padded image xp (C, Hp, Wp), xp[c*plane + kh*dh*Wp + kw*dw + q], once the pixels run over the
// padded width (q = oh*Wp + ow, ow < Wp); gy is packed transposed over the same q with zeros at ow >= OW, so
// those columns add nothing (but 0 * inf: an infinite input can turn entries of its channel's gw that the
// GEMM path gives as +-inf or finite into NaN; that channel's gradient is not finite either way). Nothing is
// im2col-packed: the old path gathered every column of col once per call, costly when O is small. Threads
// take contiguous tile ranges; every tile's sum runs over the depth in the same order, so the result does not
// depend on the thread count.
void conv2d_backward_weight_rows(float* gw, const float* gy, const float* x, const Conv2dShape& s,
                                 const GemmUkernel& uk, int v) {
  const kernels_detail::ConvRowsUkernel& rk = kernels_detail::conv_ukernels(uk.isa).rows[v];
  const int64_t nv = int64_t{1} << v, cols = 16 * nv, MR = rk.mr;
  KG_CHECK(MR >= 1 && MR <= kernels_detail::kMaxUkernelRows, "conv2d_backward_weight: row tile of ", MR);
  const int64_t OH = s.OH(), OW = s.OW(), pixels = OH * OW, ckk = s.C * s.KH * s.KW;
  const int64_t Hp = s.H + 2 * s.pad_h, Wp = s.W + 2 * s.pad_w, plane = Hp * Wp;
  // The last row (c = C-1, the last tap) reads up to (KW-1)*dw floats past the C planes.
  const int64_t slack = (s.KW - 1) * s.dil_w + 16;
  const int64_t tiles = (ckk + MR - 1) / MR;
  std::vector<int64_t> off(static_cast<size_t>(tiles * MR));
  for (int64_t k = 0; k < tiles * MR; ++k) {
    const int64_t kk = std::min(k, ckk - 1), c = kk / (s.KH * s.KW), t = kk % (s.KH * s.KW);
    off[static_cast<size_t>(k)] = c * plane + t / s.KW * s.dil_h * Wp + t % s.KW * s.dil_w;
  }
  float* xp = workspace(WorkspaceSlot::conv_col, static_cast<size_t>(s.C * plane + slack));
  std::fill(xp + s.C * plane, xp + s.C * plane + slack, 0.f);
  // gy^T is packed a chunk of whole output rows at a time (<= kChunkSteps depth steps, 8 MiB at 64 channels),
  // not the whole image at once (79 MB at 64 channels and 480x640).
  constexpr int64_t kChunkSteps = 32768;
  const int64_t chunk_rows = std::max<int64_t>(1, kChunkSteps / Wp), chunk = chunk_rows * Wp;
  float* bp = workspace(WorkspaceSlot::conv_acc, static_cast<size_t>(cols * chunk));
  float* gwt = workspace(WorkspaceSlot::conv_w, static_cast<size_t>(tiles * MR * cols));
  std::fill(gwt, gwt + tiles * MR * cols, 0.f);
  constexpr int64_t kDepthBlock = 512;  // gy^T block (<= 128 KiB) in L2, the tile's rows (<= 24 KiB) in L1
  for (int64_t b = 0; b < s.B; ++b) {
    pad_images(xp, x + b * s.C * s.H * s.W, 1, s, Wp);
    const float* gyb = gy + b * s.O * pixels;
    for (int64_t r0 = 0; r0 < OH; r0 += chunk_rows) {
      const int64_t r1 = std::min(OH, r0 + chunk_rows), q0 = r0 * Wp, steps = (r1 - r0) * Wp;
      // gy^T of output rows [r0, r1) in groups of 16 channels (group g at bp + g*16*chunk, 16 floats a depth
      // step), transposed in registers.
      parallel_for(r0, r1, 8, [&](int64_t h0, int64_t h1) {
        for (int64_t h = h0; h < h1; ++h)
          for (int64_t g = 0; g < nv; ++g) {
            float* d = bp + g * 16 * chunk + (h - r0) * Wp * 16;
            const int64_t rows = std::min<int64_t>(16, s.O - g * 16);
            if (rows > 0)
              uk.pack_a(d, gyb, pixels, false, g * 16, rows, h * OW, OW, 16);
            else
              std::fill(d, d + OW * 16, 0.f);
            std::fill(d + OW * 16, d + Wp * 16, 0.f);
          }
      });
      parallel_for(0, tiles, 1, [&](int64_t t0, int64_t t1) {
        const float* rows[kernels_detail::kMaxUkernelRows];
        for (int64_t pc = 0; pc < steps; pc += kDepthBlock) {
          const int64_t kc = std::min(kDepthBlock, steps - pc);
          for (int64_t t = t0; t < t1; ++t) {
            for (int64_t i = 0; i < MR; ++i) rows[i] = xp + off[static_cast<size_t>(t * MR + i)] + q0 + pc;
            rk.fn(kc, rows, bp + pc * 16, 16 * chunk, gwt + t * MR * cols, cols);
          }
        }
      });
    }
  }
  parallel_for(0, s.O, 1, [&](int64_t o0, int64_t o1) {
    for (int64_t o = o0; o < o1; ++o)
      for (int64_t k = 0; k < ckk; ++k) gw[o * ckk + k] = gwt[k * cols + o];
  });
}

}  // namespace

void conv2d_backward_weight(float* gw, float* gbias, const float* gy, const float* x, const Conv2dShape& s,
                            Isa isa) {
  conv2d_check_shape(s);
  const GemmUkernel& uk = conv_ukernel(isa);
  const int64_t OH = s.OH(), OW = s.OW(), ckk = s.C * s.KH * s.KW, pixels = OH * OW;
  if (gbias) {
    // Channels in parallel (each one's sum as in a serial loop, so the same bits): serial, this was 2.4 % of
    // a 64 -> 64 3x3 backward weight at 240x320.
    const auto& kt = kernels_for(isa);
    parallel_for(0, s.O, std::max<int64_t>(1, 32768 / std::max<int64_t>(1, s.B * pixels)),
                 [&](int64_t o0, int64_t o1) {
                   for (int64_t o = o0; o < o1; ++o) {
                     float acc = 0.f;
                     for (int64_t b = 0; b < s.B; ++b) acc += kt.sum(gy + (b * s.O + o) * pixels, pixels);
                     gbias[o] = acc;
                   }
                 });
  }
  if (kernels_detail::winograd_backward_weight_applies(s, uk)) {
    kernels_detail::conv2d_winograd_backward_weight(gw, gy, x, s, uk);
    return;
  }
  const int rows_variant = s.O <= 16 ? 0 : s.O <= 32 ? 1 : 2;
  if (s.O <= 64 && s.stride_h == 1 && s.stride_w == 1 &&
      kernels_detail::conv_ukernels(uk.isa).rows[rows_variant].fn &&
      kernels_detail::kernel_tuning().conv_rows) {
    conv2d_backward_weight_rows(gw, gy, x, s, uk, rows_variant);
    return;
  }
  // gw (O x ckk) = sum_b gy_b (O x pixels) * colT_b (pixels x ckk), one GEMM per image over all pixels (the
  // driver blocks the depth). colT_b(n, k) = xp[row_base[n] + col_off[k]] on the zero-padded image xp, so the
  // GEMM's B panels are gathered straight from the image: no column buffer, no extra pass.
  const int64_t Hp = s.H + 2 * s.pad_h, Wp = s.W + 2 * s.pad_w, plane = Hp * Wp;
  KG_CHECK(s.C * plane < (int64_t(1) << 29), "conv2d_backward_weight: padded input of ", s.C, "x", Hp, "x",
           Wp, " exceeds the 2^29-float gather range");
  std::vector<int64_t> row_base(static_cast<size_t>(pixels));
  for (int64_t oh = 0; oh < OH; ++oh)
    for (int64_t ow = 0; ow < OW; ++ow)
      row_base[static_cast<size_t>(oh * OW + ow)] = oh * s.stride_h * Wp + ow * s.stride_w;
  std::vector<int32_t> col_off(static_cast<size_t>(ckk));
  for (int64_t c = 0; c < s.C; ++c)
    for (int64_t kh = 0; kh < s.KH; ++kh)
      for (int64_t kw = 0; kw < s.KW; ++kw)
        col_off[static_cast<size_t>((c * s.KH + kh) * s.KW + kw)] =
            static_cast<int32_t>(c * plane + kh * s.dil_h * Wp + kw * s.dil_w);
  float* xp = workspace(WorkspaceSlot::conv_col, static_cast<size_t>(s.C * plane));
  for (int64_t b = 0; b < s.B; ++b) {
    pad_images(xp, x + b * s.C * s.H * s.W, 1, s, Wp);
    const kernels_detail::MatrixASource as(gy + b * s.O * pixels, pixels, false, uk.pack_a);
    const kernels_detail::GatherBSource bs(xp, row_base.data(), col_off.data(), uk.pack_gather_b);
    kernels_detail::gemm_driver(uk, s.O, ckk, pixels, 1.f, as, bs, b == 0 ? 0.f : 1.f, gw, ckk, true);
  }
}

}  // namespace kg
