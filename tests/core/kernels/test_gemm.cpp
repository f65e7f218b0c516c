// SGEMM of every ISA against ref::gemm_ref in double: all transpose combinations, odd sizes, alpha/beta,
// beta = 0 ignoring NaN in C, leading dimensions larger than the width, threaded and serial paths.
// Tolerance: max |C - C_ref| <= 1e-5 * K * max|a||b| scale (inputs in [-1, 1], so 1e-5 * K), i.e. float
// rounding of a K-term dot product with generous headroom.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <limits>
#include <stdexcept>
#include <string>
#include <tuple>
#include <vector>

#include "core/kernels/gemm.h"
#include "core/kernels/kernels.h"
#include "core/kernels/ref/gemm.h"
#include "core/kernels/tuning.h"
#include "core/parallel.h"
#include "gemm_candidates.h"
#include "kernel_test_util.h"

namespace kg {
namespace {

struct GemmCase {
  bool ta, tb;
  int64_t M, N, K;
  float alpha, beta;
};

// Runs one case on `isa` with padded leading dimensions and returns the max abs error vs the f64 reference.
double gemm_error(Isa isa, const GemmCase& c, uint32_t seed) {
  const int64_t arows = c.ta ? c.K : c.M, acols = c.ta ? c.M : c.K;
  const int64_t brows = c.tb ? c.N : c.K, bcols = c.tb ? c.K : c.N;
  const int64_t lda = acols + 3, ldb = bcols + 5, ldc = c.N + 2;
  auto a = test::random_floats(arows * lda, -1, 1, seed);
  auto b = test::random_floats(brows * ldb, -1, 1, seed + 1);
  auto c0 = test::random_floats(c.M * ldc, -1, 1, seed + 2);
  std::vector<float> cf = c0;
  if (c.beta == 0.f)
    for (auto& v : cf) v = std::numeric_limits<float>::quiet_NaN();  // must be ignored
  kernels_for(isa).sgemm(c.ta, c.tb, c.M, c.N, c.K, c.alpha, a.data(), lda, b.data(), ldb, c.beta, cf.data(),
                         ldc);
  std::vector<double> ad(a.begin(), a.end()), bd(b.begin(), b.end()), cd(c0.begin(), c0.end());
  ref::gemm_ref<double>(c.ta, c.tb, c.M, c.N, c.K, c.alpha, ad.data(), lda, bd.data(), ldb, c.beta, cd.data(),
                        ldc);
  double err = 0;
  for (int64_t i = 0; i < c.M; ++i)
    for (int64_t j = 0; j < c.N; ++j) {
      const double d = std::fabs(cf[i * ldc + j] - cd[i * ldc + j]);
      if (!(d <= err)) err = std::isnan(d) ? std::numeric_limits<double>::infinity() : d;
    }
  // Padding columns of C beyond N must be untouched.
  for (int64_t i = 0; i < c.M; ++i)
    for (int64_t j = c.N; j < ldc; ++j)
      if (!(cf[i * ldc + j] == c0[i * ldc + j]) && !(c.beta == 0.f && std::isnan(cf[i * ldc + j])))
        return std::numeric_limits<double>::infinity();
  return err;
}

// Every case within float rounding of a (K+1)-term sum scaled by |alpha| + |beta|.
template <size_t N>
void expect_close(Isa isa, const GemmCase (&cases)[N], uint32_t seed) {
  for (const auto& c : cases) {
    const double err = gemm_error(isa, c, seed++);
    EXPECT_LE(err, 1e-5 * (c.K + 1) * (std::fabs(c.alpha) + std::fabs(c.beta)))
        << "ta=" << c.ta << " tb=" << c.tb << " M=" << c.M << " N=" << c.N << " K=" << c.K
        << " alpha=" << c.alpha << " beta=" << c.beta;
  }
}

// C = A * B + beta * C0 (plain A, M x K, and B, K x N; C's rows ldc floats apart), computed by a threaded
// call and by a serial one (made inside a parallel region), from the same random C0.
struct ThreadedAndSerial {
  std::vector<float> c0, threaded, serial;
};
ThreadedAndSerial threaded_and_serial(Isa isa, int64_t M, int64_t N, int64_t K, float beta, int64_t ldc,
                                      uint32_t seed) {
  const auto a = test::random_floats(M * K, -1, 1, seed), b = test::random_floats(K * N, -1, 1, seed + 1);
  ThreadedAndSerial r;
  r.c0 = test::random_floats(M * ldc, -1, 1, seed + 2);
  r.threaded = r.serial = r.c0;
  const auto& t = kernels_for(isa);
  t.sgemm(false, false, M, N, K, 1.f, a.data(), K, b.data(), N, beta, r.threaded.data(), ldc);
  parallel_for(0, 2, 1, [&](int64_t b0, int64_t) {
    if (b0 == 0) t.sgemm(false, false, M, N, K, 1.f, a.data(), K, b.data(), N, beta, r.serial.data(), ldc);
  });
  return r;
}

class KernelsGemm : public ::testing::TestWithParam<Isa> {
 protected:
  void SetUp() override {
    if (!isa_supported(GetParam()))
      GTEST_SKIP() << isa_name(GetParam()) << " not supported on this CPU/build";
  }
};

TEST_P(KernelsGemm, OddSizesAllTransposes) {
  const int64_t sizes[] = {1, 7, 17, 33, 100};
  uint32_t seed = 1;
  for (bool ta : {false, true})
    for (bool tb : {false, true})
      for (int64_t M : sizes)
        for (int64_t N : sizes)
          for (int64_t K : {int64_t(1), int64_t(17), int64_t(100)}) {
            const GemmCase c{ta, tb, M, N, K, 1.f, 0.f};
            const double err = gemm_error(GetParam(), c, seed++);
            ASSERT_LE(err, 1e-5 * K) << "ta=" << ta << " tb=" << tb << " M=" << M << " N=" << N << " K=" << K;
          }
}

TEST_P(KernelsGemm, AlphaBeta) {
  const GemmCase cases[] = {{false, false, 33, 65, 40, 0.5f, 1.f}, {true, false, 20, 70, 31, -2.f, 0.25f},
                            {false, true, 57, 33, 129, 1.f, -1.f}, {true, true, 15, 47, 9, 3.f, 2.f},
                            {false, false, 16, 32, 0, 1.f, 0.5f},  {false, false, 16, 32, 5, 0.f, 2.f}};
  expect_close(GetParam(), cases, 100);
}

// Larger than one cache block in every dimension, so the blocking, the thread split and edge tiles all run.
TEST_P(KernelsGemm, LargerThanBlocks) {
  const GemmCase cases[] = {{false, false, 257, 700, 520, 1.f, 0.f},
                            {true, true, 400, 257, 391, 1.f, 1.f},
                            {false, true, 700, 100, 450, 1.f, 0.f},
                            {true, false, 64, 1500, 576, 1.f, 0.f}};
  uint32_t seed = 200;
  for (const auto& c : cases) {
    const double err = gemm_error(GetParam(), c, seed++);
    EXPECT_LE(err, 1e-5 * c.K) << "ta=" << c.ta << " tb=" << c.tb << " M=" << c.M << " N=" << c.N
                               << " K=" << c.K;
  }
}

// Serial inside a parallel region gives the same numbers as the threaded call (split is along M or N only,
// never K, so results are bitwise identical).
TEST_P(KernelsGemm, ThreadedEqualsSerial) {
  const auto r = threaded_and_serial(GetParam(), 150, 300, 200, 0.f, 300, 7);
  EXPECT_EQ(r.threaded, r.serial);
}

// C = A * B^T with a small C and a long depth: the AVX-512 dot-product path (gemm.cpp, use_dot), with partial
// 4 x 4 tiles, a depth tail, several 4096-long depth parts and alpha / beta; other ISAs take the packed GEMM.
TEST_P(KernelsGemm, SmallCLongDepth) {
  const GemmCase cases[] = {{false, true, 1, 1, 1024, 1.f, 0.f},   {false, true, 3, 5, 1500, 1.f, 0.f},
                            {false, true, 4, 4, 4096, 0.5f, 1.f},  {false, true, 7, 9, 5000, -2.f, 0.25f},
                            {false, true, 16, 16, 8193, 1.f, 0.f}, {false, true, 32, 32, 1024, 1.f, -1.f},
                            {false, true, 5, 200, 1030, 1.f, 0.f}, {false, true, 2, 3, 20000, 1.f, 2.f}};
  expect_close(GetParam(), cases, 300);
}

// The dot path's depth parts have a fixed length, so a call inside a parallel region (serial) and a threaded
// call give the same bits; and it agrees with the packed GEMM it replaces.
TEST_P(KernelsGemm, SmallCLongDepthThreadedEqualsSerialAndPacked) {
  const int64_t M = 12, N = 20, K = 9000;
  auto a = test::random_floats(M * K, -1, 1, 17), b = test::random_floats(N * K, -1, 1, 18);
  std::vector<float> c1(M * N), c2(M * N), c3(M * N);
  const auto& t = kernels_for(GetParam());
  t.sgemm(false, true, M, N, K, 1.f, a.data(), K, b.data(), K, 0.f, c1.data(), N);
  parallel_for(0, 2, 1, [&](int64_t b0, int64_t) {
    if (b0 == 0) t.sgemm(false, true, M, N, K, 1.f, a.data(), K, b.data(), K, 0.f, c2.data(), N);
  });
  EXPECT_EQ(c1, c2);
  kg::kernels_detail::kernel_tuning().gemm_dot = false;
  t.sgemm(false, true, M, N, K, 1.f, a.data(), K, b.data(), K, 0.f, c3.data(), N);
  kg::kernels_detail::kernel_tuning().gemm_dot = true;
  for (int64_t i = 0; i < M * N; ++i) EXPECT_NEAR(c1[i], c3[i], 1e-5 * K) << i;
}

// Where A would be packed three or more times (once per NC block of each thread's columns), the driver packs
// it once up front and the threads read it in place: the same products in the same order, so the same bits as
// packing per block, threaded (split over N and over M), serial (inside a parallel region), A transposed, M
// not a multiple of the tile and K not of the depth block; and within rounding of the f64 reference.
TEST_P(KernelsGemm, PrepackedAEqualsPackedPerBlock) {
  const GemmCase cases[] = {{false, false, 70, 2100, 1000, 1.f, 0.f},
                            {true, false, 70, 2100, 1000, 0.5f, 1.f},
                            {false, true, 2000, 2200, 40, 1.f, 0.f},
                            {true, true, 2000, 2200, 40, -1.f, 0.25f}};
  expect_close(GetParam(), cases, 400);
  const auto& t = kernels_for(GetParam());
  for (const auto& c : cases) {
    const int64_t lda = c.ta ? c.M : c.K, ldb = c.tb ? c.K : c.N;
    auto a = test::random_floats(c.M * c.K, -1, 1, 21), b = test::random_floats(c.K * c.N, -1, 1, 22);
    const auto c0 = test::random_floats(c.M * c.N, -1, 1, 23);
    auto run = [&](bool prepack, bool serial) {
      std::vector<float> out = c0;
      kg::kernels_detail::kernel_tuning().gemm_prepack = prepack;
      auto call = [&] {
        t.sgemm(c.ta, c.tb, c.M, c.N, c.K, c.alpha, a.data(), lda, b.data(), ldb, c.beta, out.data(), c.N);
      };
      if (serial)
        parallel_for(0, 2, 1, [&](int64_t b0, int64_t) {
          if (b0 == 0) call();
        });
      else
        call();
      kg::kernels_detail::kernel_tuning().gemm_prepack = true;
      return out;
    };
    EXPECT_EQ(run(true, false), run(false, false)) << "M=" << c.M << " N=" << c.N << " K=" << c.K;
    EXPECT_EQ(run(true, true), run(false, true)) << "serial M=" << c.M << " N=" << c.N << " K=" << c.K;
  }
}

// The threads share the last block of each one's range panel by panel (gemm.cpp, GemmTail): the same products
// in the same order whoever computes a panel, so the same bits as without sharing and as serial. Split over N
// and over M, A packed up front (read in place), transposes, edges of every tile, 2-4 threads; the owners
// made to wait so that the other threads take panels (and at least one must have). Ranges of one block are
// not shared.
TEST_P(KernelsGemm, TailSharingIsBitIdentical) {
  // Each range must hold two or more blocks to be shared (K > KC = 384 here, or N > NC).
  const GemmCase cases[] = {{false, false, 300, 1000, 500, 1.f, 0.f},
                            {false, false, 2000, 40, 800, 0.5f, 1.f},
                            {true, false, 70, 2100, 1000, 1.f, 0.f},
                            {false, true, 257, 700, 391, -1.f, 0.25f},
                            {true, true, 1000, 130, 400, 2.f, -1.f}};
  const auto& t = kernels_for(GetParam());
  const int threads_before = num_threads();
  const int64_t helped_before = kg::kernels_detail::gemm_tail_panels_helped();
  for (const auto& c : cases) {
    const int64_t lda = c.ta ? c.M : c.K, ldb = c.tb ? c.K : c.N;
    auto a = test::random_floats(c.M * c.K, -1, 1, 31), b = test::random_floats(c.K * c.N, -1, 1, 32);
    const auto c0 = test::random_floats(c.M * c.N, -1, 1, 33);
    auto run = [&](int threads, bool sharing, int delay_us) {
      std::vector<float> out = c0;
      set_num_threads(threads);
      kg::kernels_detail::kernel_tuning().gemm_tail_sharing = sharing;
      kg::kernels_detail::kernel_tuning().gemm_tail_owner_delay_us = delay_us;
      t.sgemm(c.ta, c.tb, c.M, c.N, c.K, c.alpha, a.data(), lda, b.data(), ldb, c.beta, out.data(), c.N);
      kg::kernels_detail::kernel_tuning().gemm_tail_owner_delay_us = 0;
      kg::kernels_detail::kernel_tuning().gemm_tail_sharing = true;
      set_num_threads(threads_before);
      return out;
    };
    const auto serial = run(1, false, 0);
    for (int threads : {2, 3, 4}) {
      EXPECT_EQ(run(threads, false, 0), serial) << threads << " threads, M=" << c.M << " N=" << c.N;
      EXPECT_EQ(run(threads, true, 0), serial) << threads << " threads, M=" << c.M << " N=" << c.N;
      EXPECT_EQ(run(threads, true, 3000), serial)
          << threads << " threads, delayed, M=" << c.M << " N=" << c.N;
    }
  }
  EXPECT_GT(kg::kernels_detail::gemm_tail_panels_helped(), helped_before);
}

// An exception in one thread's range (here its A packing, before its last block is published) comes back to
// the caller, and no other thread waits for that block: the call ends.
TEST_P(KernelsGemm, ExceptionInOneThreadIsRethrown) {
  const auto& uk = kernels_detail::gemm_ukernel(GetParam());
  struct FailingRows final : kernels_detail::GemmASource {
    const kernels_detail::GemmASource& inner;
    int64_t first_bad_row;
    FailingRows(const kernels_detail::GemmASource& in, int64_t bad) : inner(in), first_bad_row(bad) {}
    void pack(float* dst, int64_t i0, int64_t mc, int64_t p0, int64_t kc, int mr) const override {
      if (i0 + mc > first_bad_row)
        throw std::runtime_error("FailingRows: row block from " + std::to_string(i0));
      inner.pack(dst, i0, mc, p0, kc, mr);
    }
  };
  // Split over M (N narrow), three depth blocks a range: the second half of the rows fails at its first
  // block.
  const int64_t M = 2000, N = 40, K = 800;
  auto a = test::random_floats(M * K, -1, 1, 41), b = test::random_floats(K * N, -1, 1, 42);
  std::vector<float> c(static_cast<size_t>(M * N), 0.f);
  const kernels_detail::MatrixASource as(a.data(), K, false, uk.pack_a);
  const kernels_detail::MatrixBSource bs(b.data(), N, false, uk.pack_b);
  const FailingRows failing(as, M / 2 + 100);
  const int threads_before = num_threads();
  for (int threads : {2, 3, 4}) {
    set_num_threads(threads);
    EXPECT_THROW(kernels_detail::gemm_driver(uk, M, N, K, 1.f, failing, bs, 0.f, c.data(), N, true),
                 std::runtime_error)
        << threads << " threads";
  }
  set_num_threads(threads_before);
}

// pack_a_flipped (conv backward input's A' = w transposed with its taps reversed) against its definition, bit
// for bit: panels of the ISA's mr rows and of other heights, a short last panel (zero padding), depth ranges
// starting and ending inside a channel's taps, kk = 1, 4, 9 (in registers on AVX-512) and 25 (its scalar
// fallback).
TEST_P(KernelsGemm, PackAFlippedMatchesDefinition) {
  const auto& uk = kernels_detail::gemm_ukernel(GetParam());
  const int64_t rows = 37, O = 6;
  for (int64_t kk : {1, 4, 9, 25}) {
    const auto w = test::random_floats(O * rows * kk, -1, 1, static_cast<uint32_t>(300 + kk));
    for (int mr : {uk.mr, 5}) {
      for (int64_t i0 : {int64_t{0}, int64_t{mr}}) {
        for (int64_t mc : {int64_t{mr}, int64_t{2 * mr + 3}, rows - i0}) {
          if (i0 + mc > rows) continue;
          for (int64_t p0 : {int64_t{0}, kk / 2 + 1, 2 * kk + 1}) {
            for (int64_t kc : {int64_t{1}, kk, 3 * kk + 2}) {
              if (p0 + kc > O * kk) continue;
              const int64_t panels = (mc + mr - 1) / mr;
              std::vector<float> got(static_cast<size_t>(panels * mr * kc + 16), 7.f);
              uk.pack_a_flipped(got.data(), w.data(), rows, kk, i0, mc, p0, kc, mr);
              for (int64_t r0 = 0; r0 < panels * mr; r0 += mr)
                for (int64_t p = 0; p < kc; ++p)
                  for (int64_t i = 0; i < mr; ++i) {
                    const int64_t c = i0 + r0 + i, o = (p0 + p) / kk, t = (p0 + p) % kk;
                    const float want =
                        r0 + i < mc ? w[static_cast<size_t>((o * rows + c) * kk + kk - 1 - t)] : 0.f;
                    ASSERT_EQ(got[static_cast<size_t>(r0 * kc + p * mr + i)], want)
                        << "kk=" << kk << " mr=" << mr << " i0=" << i0 << " mc=" << mc << " p0=" << p0
                        << " kc=" << kc << " r0=" << r0 << " p=" << p << " i=" << i;
                  }
              ASSERT_EQ(got[static_cast<size_t>(panels * mr * kc)], 7.f) << "wrote past the panels";
            }
          }
        }
      }
    }
  }
}

// The AVX-512 micro-kernel runs two depth steps an iteration (plus a one-step tail for odd kc); candidate 7
// is the same 14 x 32 tile one step at a time. Same sums in the same order, so the results must agree bit for
// bit, for even and odd depths, beta 0 (C ignored, NaN there) and beta 1.
TEST(GemmUkernelAvx512, TwoStepLoopEqualsOneStep) {
  if (!isa_supported(Isa::avx512)) GTEST_SKIP() << "avx512 not supported on this CPU/build";
  const kernels_detail::GemmUkernel two = kernels_detail::gemm_ukernel(Isa::avx512);
  kernels_detail::GemmUkernel one = two;
  ASSERT_TRUE(kg::kernels_detail::gemm_ukernel_candidate_avx512(7, one));
  ASSERT_EQ(one.mr, two.mr);
  ASSERT_EQ(one.nr, two.nr);
  ASSERT_NE(one.fn, two.fn);
  const int64_t ldc = two.nr + 3;
  for (int64_t kc : {1, 2, 3, 64, 383, 384}) {
    const auto a = test::random_floats(two.mr * kc, -1, 1, static_cast<uint32_t>(kc));
    const auto b = test::random_floats(two.nr * kc, -1, 1, static_cast<uint32_t>(kc + 1000));
    for (float beta : {0.f, 1.f}) {
      // The kernels read A and B as packed panels, 64-byte aligned (as the driver's workspace is).
      float* ap = static_cast<float*>(std::aligned_alloc(64, (a.size() * 4 + 63) / 64 * 64));
      float* bp = static_cast<float*>(std::aligned_alloc(64, (b.size() * 4 + 63) / 64 * 64));
      std::copy(a.begin(), a.end(), ap);
      std::copy(b.begin(), b.end(), bp);
      auto c1 = test::random_floats(two.mr * ldc, -1, 1, 5);
      if (beta == 0.f) std::fill(c1.begin(), c1.end(), std::numeric_limits<float>::quiet_NaN());
      auto c2 = c1;
      one.fn(kc, ap, bp, c1.data(), ldc, 0.5f, beta);
      two.fn(kc, ap, bp, c2.data(), ldc, 0.5f, beta);
      std::free(ap);
      std::free(bp);
      for (size_t i = 0; i < c1.size(); ++i) {
        if (static_cast<int64_t>(i % ldc) >= two.nr) continue;  // beyond the tile: untouched by both
        ASSERT_EQ(c1[i], c2[i]) << "kc=" << kc << " beta=" << beta << " at " << i;
      }
    }
  }
}

// The driver splits N among the threads unless their column ranges would conflict in C (gemm.cpp,
// split_for): rows not a multiple of 64 bytes apart (or C off a line) make the ranges meet inside cache
// lines, rows a large power of two apart put every range into the same part of the L2's sets. Then it splits
// M, if M has at least 16 panels a thread and N < 2M. Either split gives the same bits as the serial product.
TEST_P(KernelsGemm, SplitsMWhereColumnRangesWouldConflict) {
  const Isa isa = GetParam();
  const int64_t mr = kernels_detail::gemm_ukernel(isa).mr,
                M = 40 * mr;            // 40 panels; M % 16 == 0 for 4, 6, 14
  alignas(64) static float c_line[32];  // only its address is used
  const float* c = c_line;
  EXPECT_TRUE(kg::kernels_detail::gemm_splits_over_n(isa, M, M, 64, c, M, 2));  // rows on lines, sets covered
  EXPECT_FALSE(kg::kernels_detail::gemm_splits_over_n(isa, M, M, 64, c, M + 2, 2));  // rows 8 bytes off lines
  EXPECT_FALSE(kg::kernels_detail::gemm_splits_over_n(isa, M, M, 64, c + 1, M, 2));  // C off a line
  EXPECT_FALSE(kg::kernels_detail::gemm_splits_over_n(isa, M, M, 64, c, 1024, 2));   // rows 4 KiB apart
  EXPECT_FALSE(kg::kernels_detail::gemm_splits_over_n(isa, M, M + 30, 64, c, 4096, 2));  // 16 KiB apart
  EXPECT_TRUE(
      kg::kernels_detail::gemm_splits_over_n(isa, M, 2 * M, 64, c, 1024, 2));  // N >= 2M: B would cost more
  EXPECT_TRUE(
      kg::kernels_detail::gemm_splits_over_n(isa, 31 * mr, M, 64, c, 1024, 2));  // 15.5 panels a thread
  EXPECT_FALSE(kg::kernels_detail::gemm_splits_over_n(isa, M, M - 1, 64, c, M - 1, 2));  // N < M: always M
  EXPECT_TRUE(kg::kernels_detail::gemm_splits_over_n(isa, 1, 1000, 64, c, 1000, 2));     // one panel
  // Where the split over N packs A once up front (two NC blocks a thread, so four passes), set aliasing alone
  // keeps it; lines shared still do not.
  const int64_t nc = kernels_detail::gemm_ukernel(isa).nc;
  EXPECT_TRUE(kg::kernels_detail::gemm_splits_over_n(isa, 2 * nc, 3 * nc, 256, c, 4096, 2));
  EXPECT_FALSE(kg::kernels_detail::gemm_splits_over_n(isa, 2 * nc, 3 * nc, 256, c, 4097, 2));
  EXPECT_FALSE(
      kg::kernels_detail::gemm_splits_over_n(isa, 2 * nc, 3 * nc, 16, c, 4096, 2));  // A too small to prepack

  // Three transpose pairs within rounding of the reference (ldc = N + 2 in gemm_error: split over M),
  // and the threaded product (rows 4 KiB apart: split over M) equal to the serial one.
  const GemmCase cases[] = {{false, false, M, M + 20, 300, 1.f, 0.f},
                            {true, true, M, M + 20, 450, 0.5f, 1.f},
                            {true, false, M, M, 200, 1.f, 0.f}};
  expect_close(isa, cases, 500);
  const auto r = threaded_and_serial(isa, M, M + 20, 500, 0.5f, 1024, 41);
  EXPECT_EQ(r.threaded, r.serial);
}

// Where the split over N stays although its ranges conflict in C (N >= 2M here) and the depth is long, the
// product runs into a staging copy of C (gemm.cpp, split_for): the same bits as the serial product, C's
// padding columns untouched, beta applied to the copied-in C.
TEST_P(KernelsGemm, StagedCEqualsSerial) {
  const Isa isa = GetParam();
  alignas(64) static float c_line[32];
  const int64_t M = 256, K = 2048;
  EXPECT_TRUE(kg::kernels_detail::gemm_stages_c(isa, M, 1024, K, c_line, 1024, 2));       // rows 4 KiB apart
  EXPECT_TRUE(kg::kernels_detail::gemm_stages_c(isa, M, 1024, K, c_line, 1026, 2));       // rows off lines
  EXPECT_FALSE(kg::kernels_detail::gemm_stages_c(isa, M, 1024, K / 2, c_line, 1024, 2));  // depth too short
  EXPECT_FALSE(
      kg::kernels_detail::gemm_stages_c(isa, M, 1024, K, c_line, 1040, 2));  // rows on lines, sets covered
  for (const auto& [N, ldc, beta] :
       {std::tuple<int64_t, int64_t, float>{1024, 1024, 0.5f}, {1024, 1026, 0.f}}) {
    ASSERT_TRUE(kg::kernels_detail::gemm_stages_c(isa, M, N, K, c_line, ldc, 2));
    const auto r = threaded_and_serial(isa, M, N, K, beta, ldc, 51);
    EXPECT_EQ(r.threaded, r.serial) << "N=" << N << " ldc=" << ldc;
    for (int64_t i = 0; i < M; ++i)
      for (int64_t j = N; j < ldc; ++j)
        ASSERT_EQ(r.threaded[i * ldc + j], r.c0[i * ldc + j]) << i << "," << j;
  }
}

INSTANTIATE_TEST_SUITE_P(AllIsas, KernelsGemm, ::testing::ValuesIn(test::kAllIsas),
                         [](const auto& info) { return std::string(isa_name(info.param)); });

}  // namespace
}  // namespace kg
