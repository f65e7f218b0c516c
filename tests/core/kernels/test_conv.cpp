// conv2d forward / backward input / backward weight (+bias) of every ISA against the direct f64 loops of
// ref/conv.h, over shapes with stride, padding, dilation, odd sizes and batches.
// Tolerance: max abs error <= 1e-5 * (terms summed) with inputs in [-1, 1] (float rounding of the sums).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <string>
#include <vector>

#include "core/check.h"
#include "core/kernels/conv.h"
#include "core/kernels/gemm.h"
#include "core/kernels/ref/conv.h"
#include "core/kernels/tuning.h"
#include "core/kernels/winograd.h"
#include "core/parallel.h"
#include "kernel_test_util.h"

namespace kg {
namespace {

Conv2dShape shape(int64_t B, int64_t C, int64_t H, int64_t W, int64_t O, int64_t KH, int64_t KW, int64_t sh,
                  int64_t sw, int64_t ph, int64_t pw, int64_t dh, int64_t dw) {
  Conv2dShape s;
  s.B = B, s.C = C, s.H = H, s.W = W, s.O = O, s.KH = KH, s.KW = KW;
  s.stride_h = sh, s.stride_w = sw, s.pad_h = ph, s.pad_w = pw, s.dil_h = dh, s.dil_w = dw;
  return s;
}

const Conv2dShape kShapes[] = {
    shape(1, 3, 9, 11, 5, 3, 3, 1, 1, 1, 1, 1, 1),    // 3x3 pad 1
    shape(2, 4, 13, 10, 6, 7, 7, 2, 2, 3, 3, 1, 1),   // conv1-like 7x7 / 2
    shape(1, 5, 12, 17, 3, 3, 3, 1, 1, 2, 2, 2, 2),   // dilation 2
    shape(2, 6, 8, 9, 7, 1, 1, 2, 2, 0, 0, 1, 1),     // 1x1 / 2 (downsample)
    shape(1, 2, 10, 10, 4, 3, 2, 2, 1, 0, 1, 1, 3),   // asymmetric everything
    shape(1, 16, 7, 40, 33, 3, 3, 1, 1, 1, 1, 1, 1),  // more channels, N spans several tiles
    shape(1, 3, 6, 6, 2, 1, 1, 1, 1, 0, 0, 1, 1),     // 1x1 stride 1
    shape(1, 2, 5, 5, 3, 2, 2, 1, 1, 3, 3, 1, 1),     // padding larger than d(K-1): general backward path
    // Wide rows: the direct (unpacked) stride-1 path on every ISA, with partial channel blocks (O % MR != 0),
    // partial tiles at row ends, dilation, and depth beyond one KC block (C*KH*KW = 450 > 384).
    shape(1, 5, 9, 60, 17, 3, 3, 1, 1, 1, 1, 1, 1),
    shape(2, 3, 10, 62, 30, 3, 3, 1, 1, 2, 2, 2, 2),
    shape(1, 50, 6, 64, 20, 3, 3, 1, 1, 1, 1, 1, 1),
    // O = 64 (the ResNet width): 4 full 14-row blocks plus an 8-row block computed by a row-count variant.
    shape(1, 8, 4, 64, 64, 3, 3, 1, 1, 1, 1, 1, 1),
    // Narrow rows, small image: the padded-grid path (tiles spanning output rows), with two images, a partial
    // channel block, and depth beyond one KC block.
    shape(2, 7, 6, 9, 20, 3, 3, 1, 1, 1, 1, 1, 1),
    shape(1, 50, 5, 7, 16, 3, 3, 1, 1, 1, 1, 1, 1),
    // Grid rows one pad column wide (each row's left padding is the previous row's right padding) where the
    // kernel reaches no further than pad_w: wider padding than "same", no vertical padding, dilation 2 with
    // pad 2; and the two-column rows where it reaches further (pad 0, pad 1 at dilation 2).
    shape(1, 3, 8, 11, 5, 3, 3, 1, 1, 1, 2, 1, 1),
    shape(2, 6, 6, 12, 5, 3, 3, 1, 1, 0, 1, 1, 1),
    shape(1, 4, 9, 14, 6, 3, 3, 1, 1, 2, 2, 2, 2),
    shape(1, 4, 9, 10, 6, 3, 3, 1, 1, 0, 0, 1, 1),
    shape(1, 5, 9, 13, 7, 3, 3, 1, 1, 1, 1, 2, 2),
    // Grid path over a batch: 3 padded images of 128 x 266 x 22 floats (3.0 MB), so a pass takes two of them
    // (8 MiB) and then the third.
    shape(3, 128, 264, 20, 3, 3, 3, 1, 1, 1, 1, 1, 1),
    // Narrow rows and a padded image over the grid path's 8 MiB: the implicit GEMM at stride 1.
    shape(1, 2100, 30, 30, 3, 3, 3, 1, 1, 1, 1, 1, 1),
};

double max_err(const std::vector<float>& got, const std::vector<double>& want) {
  double e = 0;
  for (size_t i = 0; i < got.size(); ++i) {
    const double d = std::fabs(got[i] - want[i]);
    if (!(d <= e)) e = std::isnan(d) ? std::numeric_limits<double>::infinity() : d;
  }
  return e;
}
std::vector<double> to_double(const std::vector<float>& v) { return {v.begin(), v.end()}; }

class KernelsConv : public ::testing::TestWithParam<Isa> {
 protected:
  void SetUp() override {
    if (!isa_supported(GetParam()))
      GTEST_SKIP() << isa_name(GetParam()) << " not supported on this CPU/build";
  }
};

TEST_P(KernelsConv, ForwardMatchesDirect) {
  uint32_t seed = 1;
  for (const auto& s : kShapes) {
    for (bool with_bias : {false, true}) {
      auto x = test::random_floats(s.B * s.C * s.H * s.W, -1, 1, seed++);
      auto w = test::random_floats(s.O * s.C * s.KH * s.KW, -1, 1, seed++);
      auto bias = test::random_floats(s.O, -1, 1, seed++);
      std::vector<float> y(s.B * s.O * s.OH() * s.OW(), std::numeric_limits<float>::quiet_NaN());
      conv2d_forward(y.data(), x.data(), w.data(), with_bias ? bias.data() : nullptr, s, GetParam());
      std::vector<double> yr(y.size());
      auto xd = to_double(x), wd = to_double(w), bd = to_double(bias);
      ref::conv2d_forward_ref<double>(yr.data(), xd.data(), wd.data(), with_bias ? bd.data() : nullptr, s);
      EXPECT_LE(max_err(y, yr), 1e-5 * (s.C * s.KH * s.KW + 1))
          << "C=" << s.C << " H=" << s.H << " W=" << s.W << " O=" << s.O << " K=" << s.KH << "x" << s.KW
          << " bias=" << with_bias;
    }
  }
}

TEST_P(KernelsConv, BackwardInputMatchesDirect) {
  uint32_t seed = 100;
  for (const auto& s : kShapes) {
    auto gy = test::random_floats(s.B * s.O * s.OH() * s.OW(), -1, 1, seed++);
    auto w = test::random_floats(s.O * s.C * s.KH * s.KW, -1, 1, seed++);
    std::vector<float> gx(s.B * s.C * s.H * s.W, std::numeric_limits<float>::quiet_NaN());
    conv2d_backward_input(gx.data(), gy.data(), w.data(), s, GetParam());
    std::vector<double> gxr(gx.size());
    auto gyd = to_double(gy), wd = to_double(w);
    ref::conv2d_backward_input_ref<double>(gxr.data(), gyd.data(), wd.data(), s);
    EXPECT_LE(max_err(gx, gxr), 1e-5 * s.O * s.KH * s.KW)
        << "C=" << s.C << " H=" << s.H << " W=" << s.W << " O=" << s.O << " K=" << s.KH << "x" << s.KW
        << " stride=" << s.stride_h << "," << s.stride_w;
  }
}

TEST_P(KernelsConv, BackwardWeightMatchesDirect) {
  uint32_t seed = 200;
  for (const auto& s : kShapes) {
    auto gy = test::random_floats(s.B * s.O * s.OH() * s.OW(), -1, 1, seed++);
    auto x = test::random_floats(s.B * s.C * s.H * s.W, -1, 1, seed++);
    // Pre-filled with garbage: the entry overwrites (does not accumulate).
    std::vector<float> gw(s.O * s.C * s.KH * s.KW, 123.f), gb(s.O, 123.f);
    conv2d_backward_weight(gw.data(), gb.data(), gy.data(), x.data(), s, GetParam());
    std::vector<double> gwr(gw.size()), gbr(gb.size());
    auto gyd = to_double(gy), xd = to_double(x);
    ref::conv2d_backward_weight_ref<double>(gwr.data(), gbr.data(), gyd.data(), xd.data(), s);
    const double terms = static_cast<double>(s.B * s.OH() * s.OW());
    EXPECT_LE(max_err(gw, gwr), 1e-5 * terms) << "C=" << s.C << " O=" << s.O << " K=" << s.KH << "x" << s.KW;
    EXPECT_LE(max_err(gb, gbr), 1e-5 * terms);
    // Without a bias gradient requested the weights come out the same.
    std::vector<float> gw2(gw.size(), -7.f);
    conv2d_backward_weight(gw2.data(), nullptr, gy.data(), x.data(), s, GetParam());
    EXPECT_LE(max_err(gw2, gwr), 1e-5 * terms);
  }
}

// Big enough that the GEMM is threaded, the pixel range is split into several chunks and several cache
// blocks.
TEST_P(KernelsConv, LargerImageAllPasses) {
  const Conv2dShape s = shape(1, 24, 30, 70, 40, 3, 3, 1, 1, 1, 1, 1, 1);
  auto x = test::random_floats(s.C * s.H * s.W, -1, 1, 5), w = test::random_floats(s.O * s.C * 9, -1, 1, 6);
  auto gy = test::random_floats(s.O * s.OH() * s.OW(), -1, 1, 7), bias = test::random_floats(s.O, -1, 1, 8);
  auto xd = to_double(x), wd = to_double(w), gyd = to_double(gy), bd = to_double(bias);
  std::vector<float> y(gy.size()), gx(x.size()), gw(w.size()), gb(s.O);
  std::vector<double> yr(y.size()), gxr(gx.size()), gwr(gw.size()), gbr(gb.size());
  conv2d_forward(y.data(), x.data(), w.data(), bias.data(), s, GetParam());
  conv2d_backward_input(gx.data(), gy.data(), w.data(), s, GetParam());
  conv2d_backward_weight(gw.data(), gb.data(), gy.data(), x.data(), s, GetParam());
  ref::conv2d_forward_ref<double>(yr.data(), xd.data(), wd.data(), bd.data(), s);
  ref::conv2d_backward_input_ref<double>(gxr.data(), gyd.data(), wd.data(), s);
  ref::conv2d_backward_weight_ref<double>(gwr.data(), gbr.data(), gyd.data(), xd.data(), s);
  EXPECT_LE(max_err(y, yr), 1e-5 * 217);
  EXPECT_LE(max_err(gx, gxr), 1e-5 * 360);
  EXPECT_LE(max_err(gw, gwr), 1e-5 * 2100);
  EXPECT_LE(max_err(gb, gbr), 1e-5 * 2100);
}

INSTANTIATE_TEST_SUITE_P(AllIsas, KernelsConv, ::testing::ValuesIn(test::kAllIsas),
                         [](const auto& info) { return std::string(isa_name(info.param)); });

// Backward weight's in-place row path (AVX-512: stride 1, O <= 64): the 16 / 32 / 64-column micro-kernels
// with partial channel groups (O = 1, 17, 33, 40), tiles past the last im2col row (C*KH*KW not a multiple of
// the tile height), shapes without junk columns (KW = 1, no horizontal padding) whose depth is odd or spans a
// 512-step block plus an odd rest (the one-step tail counts there), dilation, wide kernels, batches, and an
// image whose gy^T is packed in two chunks of output rows. Checked against the f64 loops, against the GEMM
// path (switched off), and 1 thread against 2 bit for bit.
TEST(KernelsConvRows, BackwardWeightRowPathMatchesReferenceAndGemmPath) {
  if (!isa_supported(Isa::avx512)) GTEST_SKIP() << "avx512 not supported on this CPU/build";
  const Conv2dShape shapes[] = {
      shape(1, 3, 7, 9, 5, 1, 1, 1, 1, 0, 0, 1, 1),      // 1x1, 63 pixels: odd depth, no junk columns
      shape(2, 4, 23, 25, 16, 1, 1, 1, 1, 0, 0, 1, 1),   // 575 = 512 + 63 depth steps, two images
      shape(1, 4, 9, 7, 17, 3, 1, 1, 1, 1, 0, 1, 1),     // 3x1, no junk, odd depth; 17 channels: 32 columns
      shape(3, 5, 12, 17, 32, 3, 3, 1, 1, 1, 1, 1, 1),   // 3x3 same, three images
      shape(1, 6, 11, 13, 33, 3, 3, 1, 1, 2, 2, 2, 2),   // dilation 2, 33 channels: 64 columns
      shape(1, 3, 10, 12, 40, 5, 5, 1, 1, 2, 2, 1, 1),   // 5x5
      shape(2, 7, 20, 31, 64, 3, 3, 1, 1, 1, 1, 1, 1),   // the ResNet width; 63 rows: a partial last tile
      shape(1, 2, 6, 8, 1, 2, 3, 1, 1, 0, 1, 1, 1),      // one channel out, even kernel height
      shape(2, 2, 200, 180, 8, 3, 3, 1, 1, 1, 1, 1, 1),  // 36,400 depth steps: gy^T packed in two chunks
  };
  uint32_t seed = 900;
  for (const auto& s : shapes) {
    const auto gy = test::random_floats(s.B * s.O * s.OH() * s.OW(), -1, 1, seed++);
    const auto x = test::random_floats(s.B * s.C * s.H * s.W, -1, 1, seed++);
    std::vector<double> gwr(static_cast<size_t>(s.O * s.C * s.KH * s.KW)), gbr(static_cast<size_t>(s.O));
    const auto gyd = to_double(gy), xd = to_double(x);
    ref::conv2d_backward_weight_ref<double>(gwr.data(), gbr.data(), gyd.data(), xd.data(), s);
    const double tol = 1e-5 * static_cast<double>(s.B * s.OH() * s.OW());
    const auto run = [&](bool rows, int threads) {
      kg::kernels_detail::kernel_tuning().conv_rows = rows;
      const int saved = num_threads();
      set_num_threads(threads);
      std::vector<float> gw(gwr.size(), 55.f);
      conv2d_backward_weight(gw.data(), nullptr, gy.data(), x.data(), s, Isa::avx512);
      set_num_threads(saved);
      kg::kernels_detail::kernel_tuning().conv_rows = true;
      return gw;
    };
    const auto rows2 = run(true, 2), rows1 = run(true, 1), gemm = run(false, 2);
    const std::string what = "C=" + std::to_string(s.C) + " O=" + std::to_string(s.O) +
                             " K=" + std::to_string(s.KH) + "x" + std::to_string(s.KW) +
                             " B=" + std::to_string(s.B);
    EXPECT_LE(max_err(rows2, gwr), tol) << what;
    EXPECT_LE(max_err(gemm, gwr), tol) << what;
    EXPECT_EQ(rows1, rows2) << what << ": the thread count changed the bits";
  }
}

// Winograd F(2x2, 3x3) (AVX-512): forward (with and without bias) and backward input against the f64 loops,
// for both schedules and several chunk sizes, which must all give the same bits, as must 1 and 2 threads;
// backward weight likewise, whose bits may change with the chunk size (the tiles are its depth) but not with
// the threads.
TEST(KernelsConvWinograd, MatchesReferenceForEveryScheduleAndThreadCount) {
  if (!isa_supported(Isa::avx512)) GTEST_SKIP() << "avx512 not supported on this CPU/build";
  struct Case {
    Conv2dShape s;
    std::vector<int64_t> chunks;  // tiles per chunk to try; 0 = the size-based choice
  };
  const Case cases[] = {
      {shape(1, 32, 9, 11, 32, 3, 3, 1, 1, 1, 1, 1, 1), {32, 64}},  // odd sizes: half tiles at both edges
      {shape(2, 40, 17, 23, 35, 3, 3, 1, 1, 1, 1, 1, 1),
       {32, 64, 96}},  // chunks across rows and images; O % 14
      {shape(1, 33, 20, 70, 47, 3, 3, 1, 1, 0, 0, 1, 1), {64, 1024}},  // no padding; rows of 3 groups
      {shape(1, 36, 21, 66, 32, 3, 3, 1, 1, 2, 2, 1, 1), {96, 1024}},  // padding 2
      {shape(1, 400, 12, 14, 33, 3, 3, 1, 1, 1, 1, 1, 1), {32, 96}},   // depth 400: two blocks of the GEMM
      {shape(1, 64, 40, 48, 64, 3, 3, 1, 1, 1, 1, 1, 1), {0, 64}},     // size-based: one shared chunk
      {shape(1, 32, 96, 128, 32, 3, 3, 1, 1, 1, 1, 1, 1),
       {0, 4096, 64}},  // size-based: chunks per thread;
                        // backward weight in 8 slices at 64
  };
  const auto& uk = kernels_detail::gemm_ukernel(Isa::avx512);
  const bool was_enabled =
      kg::kernels_detail::kernel_tuning().conv_winograd;  // KG_CONV_WINOGRAD may have switched it off
  kg::kernels_detail::kernel_tuning().conv_winograd = true;
  uint32_t seed = 1300;
  for (const auto& [s, chunks] : cases) {
    const auto x = test::random_floats(s.B * s.C * s.H * s.W, -1, 1, seed++);
    const auto w = test::random_floats(s.O * s.C * 9, -1, 1, seed++);
    const auto bias = test::random_floats(s.O, -1, 1, seed++);
    const auto gy = test::random_floats(s.B * s.O * s.OH() * s.OW(), -1, 1, seed++);
    std::vector<double> yr(gy.size()), gxr(x.size()), gwr(w.size()), gbr(static_cast<size_t>(s.O));
    const auto xd = to_double(x), wd = to_double(w), bd = to_double(bias), gyd = to_double(gy);
    ref::conv2d_forward_ref<double>(yr.data(), xd.data(), wd.data(), bd.data(), s);
    ref::conv2d_backward_input_ref<double>(gxr.data(), gyd.data(), wd.data(), s);
    ref::conv2d_backward_weight_ref<double>(gwr.data(), gbr.data(), gyd.data(), xd.data(), s);
    const std::string what = "C=" + std::to_string(s.C) + " O=" + std::to_string(s.O) + " " +
                             std::to_string(s.H) + "x" + std::to_string(s.W) +
                             " pad=" + std::to_string(s.pad_h) + " B=" + std::to_string(s.B);
    std::vector<float> y_first, gx_first, gw_two_threads;
    for (int64_t chunk : chunks)
      for (int threads : {2, 1}) {
        kg::kernels_detail::kernel_tuning().winograd_chunk_tiles = chunk;
        const int saved = num_threads();
        set_num_threads(threads);
        Conv2dShape f =
            s;  // the backward input's forward convolution (the test's shapes are "same" or pad 0/2)
        std::swap(f.C, f.O), f.H = s.OH(), f.W = s.OW(), f.pad_h = 2 - s.pad_h, f.pad_w = 2 - s.pad_w;
        EXPECT_TRUE(kernels_detail::winograd_applies(s, uk)) << what;
        EXPECT_TRUE(kernels_detail::winograd_applies(f, uk)) << what;
        EXPECT_EQ(kernels_detail::winograd_backward_weight_applies(s, uk), chunk > 0) << what;
        std::vector<float> y(yr.size(), std::numeric_limits<float>::quiet_NaN()), y0(y);
        std::vector<float> gx(gxr.size(), std::numeric_limits<float>::quiet_NaN());
        conv2d_forward(y.data(), x.data(), w.data(), bias.data(), s, Isa::avx512);
        conv2d_forward(y0.data(), x.data(), w.data(), nullptr, s, Isa::avx512);
        conv2d_backward_input(gx.data(), gy.data(), w.data(), s, Isa::avx512);
        std::vector<float> gw(gwr.size(), std::numeric_limits<float>::quiet_NaN());
        conv2d_backward_weight(gw.data(), nullptr, gy.data(), x.data(), s, Isa::avx512);
        set_num_threads(saved);
        kg::kernels_detail::kernel_tuning().winograd_chunk_tiles = 0;
        const std::string at =
            what + " chunk=" + std::to_string(chunk) + " threads=" + std::to_string(threads);
        EXPECT_LE(max_err(y, yr), 1e-5 * (9 * s.C + 1)) << at;
        EXPECT_LE(max_err(gx, gxr), 1e-5 * 9 * s.O) << at;
        for (size_t i = 0; i < y0.size(); ++i) y0[i] += static_cast<float>(bias[i / (s.OH() * s.OW()) % s.O]);
        EXPECT_LE(max_err(y0, yr), 1e-5 * (9 * s.C + 1)) << at << " (no bias)";
        EXPECT_LE(max_err(gw, gwr), 1e-5 * s.B * s.OH() * s.OW()) << at << " (backward weight)";
        if (threads == 2)
          gw_two_threads = gw;
        else
          EXPECT_EQ(gw, gw_two_threads) << at << ": the thread count changed the backward weight's bits";
        if (y_first.empty()) {
          y_first = y, gx_first = gx;
        } else {
          EXPECT_EQ(y, y_first) << at << ": the schedule or thread count changed the bits";
          EXPECT_EQ(gx, gx_first) << at << ": the schedule or thread count changed the bits";
        }
      }
  }
  kg::kernels_detail::kernel_tuning().conv_winograd = was_enabled;
}

// Whether shapes take Winograd: 3x3 stride 1 undilated, >= 32 channels each way, >= 96 tiles and 2^20 tiles x
// C x O, padding <= 2; backward weight also >= 128 channels each way and >= 256 tiles.
TEST(KernelsConvWinograd, AppliesOnlyWhereMeant) {
  if (!isa_supported(Isa::avx512)) GTEST_SKIP() << "avx512 not supported on this CPU/build";
  const auto& uk = kernels_detail::gemm_ukernel(Isa::avx512);
  const bool was_enabled = kg::kernels_detail::kernel_tuning().conv_winograd;
  kg::kernels_detail::kernel_tuning().conv_winograd = true;
  EXPECT_TRUE(kernels_detail::winograd_applies(shape(1, 64, 30, 40, 64, 3, 3, 1, 1, 1, 1, 1, 1), uk));
  EXPECT_TRUE(
      kernels_detail::winograd_applies(shape(4, 64, 15, 20, 64, 3, 3, 1, 1, 1, 1, 1, 1), uk));  // batch
  EXPECT_FALSE(
      kernels_detail::winograd_applies(shape(4, 32, 15, 20, 32, 3, 3, 1, 1, 1, 1, 1, 1), uk));  // 328 K
  EXPECT_FALSE(
      kernels_detail::winograd_applies(shape(1, 512, 15, 20, 512, 3, 3, 1, 1, 1, 1, 1, 1), uk));  // 80 tiles
  EXPECT_TRUE(
      kernels_detail::winograd_applies(shape(2, 512, 15, 20, 512, 3, 3, 1, 1, 1, 1, 1, 1), uk));  // 160
  EXPECT_TRUE(
      kernels_detail::winograd_applies(shape(1, 256, 23, 32, 256, 3, 3, 1, 1, 1, 1, 1, 1), uk));  // 192
  EXPECT_FALSE(kernels_detail::winograd_backward_weight_applies(
      shape(1, 512, 15, 20, 512, 3, 3, 1, 1, 1, 1, 1, 1), uk));
  EXPECT_FALSE(
      kernels_detail::winograd_applies(shape(1, 512, 10, 14, 512, 3, 3, 1, 1, 1, 1, 1, 1), uk));  // 35 tiles
  EXPECT_FALSE(kernels_detail::winograd_applies(shape(1, 16, 60, 80, 64, 3, 3, 1, 1, 1, 1, 1, 1), uk));
  EXPECT_FALSE(kernels_detail::winograd_applies(shape(1, 64, 60, 80, 16, 3, 3, 1, 1, 1, 1, 1, 1), uk));
  EXPECT_FALSE(kernels_detail::winograd_applies(shape(1, 64, 60, 80, 64, 3, 3, 2, 2, 1, 1, 1, 1), uk));
  EXPECT_FALSE(kernels_detail::winograd_applies(shape(1, 64, 60, 80, 64, 3, 3, 1, 1, 2, 2, 2, 2), uk));
  EXPECT_FALSE(kernels_detail::winograd_applies(shape(1, 64, 60, 80, 64, 5, 5, 1, 1, 2, 2, 1, 1), uk));
  EXPECT_FALSE(kernels_detail::winograd_applies(shape(1, 64, 60, 80, 64, 3, 3, 1, 1, 3, 3, 1, 1), uk));
  EXPECT_FALSE(kernels_detail::winograd_backward_weight_applies(
      shape(1, 64, 60, 80, 128, 3, 3, 1, 1, 1, 1, 1, 1), uk));
  EXPECT_TRUE(kernels_detail::winograd_backward_weight_applies(
      shape(1, 128, 60, 80, 128, 3, 3, 1, 1, 1, 1, 1, 1), uk));
  kg::kernels_detail::kernel_tuning().conv_winograd = false;
  EXPECT_FALSE(kernels_detail::winograd_applies(shape(1, 64, 30, 40, 64, 3, 3, 1, 1, 1, 1, 1, 1), uk));
  kg::kernels_detail::kernel_tuning().conv_winograd = was_enabled;
}

// KG_CONV_WINOGRAD: this process's switch follows it (unset: on); child processes of this binary check 0 and
// a bad value (which warns and keeps Winograd on).
TEST(KernelsConvWinograd, FollowsEnvironment) {
  const char* env = std::getenv("KG_CONV_WINOGRAD");
  EXPECT_EQ(kg::kernels_detail::kernel_tuning().conv_winograd, !(env && std::strcmp(env, "0") == 0));
  std::printf("conv_winograd=%s\n", kg::kernels_detail::kernel_tuning().conv_winograd ? "on" : "off");
}

TEST(KernelsConvWinograd, EnvironmentInChildProcess) {
  const auto run = [](const std::string& value) {
    int status = -1;
    const std::string out =
        test::run_self("KG_CONV_WINOGRAD=" + value, "KernelsConvWinograd.FollowsEnvironment", &status);
    EXPECT_EQ(status, 0) << out;
    return out;
  };
  EXPECT_NE(run("0").find("conv_winograd=off"), std::string::npos);
  EXPECT_NE(run("1").find("conv_winograd=on"), std::string::npos);
  const std::string bad = run("maybe");
  EXPECT_NE(bad.find("conv_winograd=on"), std::string::npos) << bad;
  EXPECT_NE(bad.find("ignoring KG_CONV_WINOGRAD=maybe"), std::string::npos) << bad;
}

TEST(KernelsConvShape, RejectsBadShapes) {
  EXPECT_THROW(conv2d_check_shape(shape(1, 0, 5, 5, 1, 3, 3, 1, 1, 0, 0, 1, 1)), Error);
  EXPECT_THROW(conv2d_check_shape(shape(1, 1, 2, 2, 1, 3, 3, 1, 1, 0, 0, 1, 1)), Error);  // empty output
  EXPECT_THROW(conv2d_check_shape(shape(1, 1, 5, 5, 1, 3, 3, 0, 1, 0, 0, 1, 1)), Error);  // stride 0
  EXPECT_NO_THROW(conv2d_check_shape(shape(1, 1, 3, 3, 1, 3, 3, 1, 1, 0, 0, 1, 1)));
}

}  // namespace
}  // namespace kg
