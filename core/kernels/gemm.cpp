// The blocked SGEMM driver (see gemm.h): packing of plain matrices, cache blocking, threading over the
// whole machine, edge tiles, and the scalar micro-kernel. Compiled without ISA flags.
#include "core/kernels/gemm.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstring>
#include <mutex>
#include <numeric>
#include <thread>
#include <vector>

#include "core/check.h"
#include "core/kernels/tuning.h"
#include "core/kernels/workspace.h"
#include "core/parallel.h"

namespace kg::kernels_detail {
namespace {

// Where sgemm's dot-product path (KernelTuning::gemm_dot) applies: C = A * B^T with M * N <= kDotMaxC and
// K >= kDotMinK (measured: docs/kernels.md, section 3).
constexpr int64_t kDotMaxC = 1024, kDotMinK = 1024;

// Scalar micro-kernel, 4 x 8: small enough for the compiler to keep the tile in SSE registers.
constexpr int kScalarMr = 4, kScalarNr = 8;
void sgemm_ukernel_4x8_scalar(int64_t kc, const float* a, const float* b, float* c, int64_t ldc, float alpha,
                              float beta) {
  float acc[kScalarMr][kScalarNr] = {};
  for (int64_t p = 0; p < kc; ++p) {
    for (int i = 0; i < kScalarMr; ++i) {
      const float ai = a[p * kScalarMr + i];
      for (int j = 0; j < kScalarNr; ++j) acc[i][j] += ai * b[p * kScalarNr + j];
    }
  }
  for (int i = 0; i < kScalarMr; ++i)
    for (int j = 0; j < kScalarNr; ++j) {
      float& ci = c[i * ldc + j];
      ci = beta == 0.f ? alpha * acc[i][j] : alpha * acc[i][j] + beta * ci;
    }
}

void sgemm_ukernel_indirect_4x8_scalar(int64_t kc, const float* a, const float* b, const int64_t* b_off,
                                       float* c, int64_t ldc, const float* bias, bool accumulate) {
  float acc[kScalarMr][kScalarNr];
  for (int i = 0; i < kScalarMr; ++i)
    for (int j = 0; j < kScalarNr; ++j) acc[i][j] = bias ? bias[i] : 0.f;
  for (int64_t p = 0; p < kc; ++p) {
    const float* bp = b + b_off[p];
    for (int i = 0; i < kScalarMr; ++i) {
      const float ai = a[p * kScalarMr + i];
      for (int j = 0; j < kScalarNr; ++j) acc[i][j] += ai * bp[j];
    }
  }
  for (int i = 0; i < kScalarMr; ++i)
    for (int j = 0; j < kScalarNr; ++j) c[i * ldc + j] = accumulate ? c[i * ldc + j] + acc[i][j] : acc[i][j];
}

}  // namespace

void fill_gemm_scalar(GemmUkernel& uk) {
  uk.mr = kScalarMr;
  uk.nr = kScalarNr;
  uk.mc = 128;
  uk.kc = 256;
  uk.nc = 1024;
  uk.fn = &sgemm_ukernel_4x8_scalar;
  uk.fn_indirect = &sgemm_ukernel_indirect_4x8_scalar;
}

namespace {

// One MR-row panel of C (rows c, mr <= MR of them real) over the packed B block pb (nc columns, depth kc)
// from the packed A micro-panel ap: the jr loop of the blocked loops. fetch_next: the next micro-panel of an
// A read in place (ap + MR * kc) is fetched into L2 a slice per micro-kernel call (it comes from memory, not
// from a block just packed into L2).
void gemm_panel(const GemmUkernel& uk, int64_t mr, const float* ap, const float* pb, int64_t nc, int64_t kc,
                float alpha, float beta, float* c, int64_t ldc, bool fetch_next) {
  const int MR = uk.mr, NR = uk.nr;
  alignas(64) float tmp[32 * 64];  // edge tile; every micro-kernel has mr * nr <= 2048
  const int64_t slice = (MR * kc * 4 + 63) / 64 / ((nc + NR - 1) / NR) * 64 + 64;
  for (int64_t jr = 0; jr < nc; jr += NR) {
    const int64_t nr = std::min<int64_t>(NR, nc - jr);
    if (fetch_next) {
      // Integer addresses: the last slice may reach past the buffer, which a prefetch never faults on.
      const uintptr_t next =
          reinterpret_cast<uintptr_t>(ap + MR * kc) + static_cast<uintptr_t>(jr / NR * slice);
      for (int64_t q = 0; q < slice; q += 64)
        __builtin_prefetch(reinterpret_cast<const void*>(next + static_cast<uintptr_t>(q)), 0, 2);
    }
    const float* bp = pb + jr * kc;
    float* cp = c + jr;
    if (nr == NR && (mr == MR || uk.fn_rows[mr])) {
      (mr == MR ? uk.fn : uk.fn_rows[mr])(kc, ap, bp, cp, ldc, alpha, beta);
      continue;
    }
    uk.fn(kc, ap, bp, tmp, NR, 1.f, 0.f);
    for (int64_t i = 0; i < mr; ++i)
      for (int64_t j = 0; j < nr; ++j) {
        float& ci = cp[i * ldc + j];
        ci = beta == 0.f ? alpha * tmp[i * NR + j] : alpha * tmp[i * NR + j] + beta * ci;
      }
  }
}

// Sharing the end of a threaded call. Each thread's range ends with one (jc, pc) block; the thread publishes
// it here and computes its MR-row panels claimed one at a time from the top, while a thread that has finished
// its own range claims them from the bottom, packing its own A panels and reading the owner's packed B block
// (which the owner leaves untouched until the parallel region ends). Every C element still gets the same
// products in the same depth order: results are bit-identical to the serial ones, whoever computes a panel.
// On this VM the two threads of a split call finished 2-12 % of the call apart with equal work (a harness of
// the driver's loops): that wait is what this recovers.
struct alignas(64) GemmTail {
  std::atomic<uint64_t> range{0};  // front << 32 | back, in panels from i_begin; empty when front >= back
  std::atomic<bool> published{false}, finished{false};
  const float* pb = nullptr;  // the block, valid once published
  int64_t i_begin = 0, i_end = 0, jc = 0, nc = 0, pc = 0, kc = 0;
  float beta = 0.f;
};

bool claim_panel(std::atomic<uint64_t>& range, bool front, int64_t& panel) {
  uint64_t v = range.load(std::memory_order_acquire);
  for (;;) {
    const uint64_t f = v >> 32, b = v & 0xffffffffu;
    if (f >= b) return false;
    const uint64_t next = front ? (f + 1) << 32 | b : f << 32 | (b - 1);
    if (range.compare_exchange_weak(v, next, std::memory_order_acq_rel, std::memory_order_acquire)) {
      panel = static_cast<int64_t>(front ? f : b - 1);
      return true;
    }
  }
}

// Tests only: the panels helpers took (KernelTuning::gemm_tail_owner_delay_us makes the owners wait).
std::atomic<int64_t> g_tail_panels_helped{0};

// Computes the panels of `t` this thread claims (from the top when it owns them). pa: this thread's A panel
// buffer (at least MR * kc floats).
void run_tail(const GemmUkernel& uk, GemmTail& t, bool owner, float alpha, const GemmASource& a, float* C,
              int64_t ldc, float* pa) {
  const int MR = uk.mr;
  if (const int delay_us = kernel_tuning().gemm_tail_owner_delay_us; owner && delay_us > 0)
    std::this_thread::sleep_for(std::chrono::microseconds(delay_us));
  int64_t q;
  while (claim_panel(t.range, owner, q)) {
    if (!owner) g_tail_panels_helped.fetch_add(1, std::memory_order_relaxed);
    const int64_t i0 = t.i_begin + q * MR, mr = std::min<int64_t>(MR, t.i_end - i0);
    const float* ap = a.packed(i0, t.pc, t.kc);
    if (!ap) {
      a.pack(pa, i0, mr, t.pc, t.kc, MR);
      ap = pa;
    }
    gemm_panel(uk, mr, ap, t.pb, t.nc, t.kc, alpha, t.beta, C + i0 * ldc + t.jc, ldc, false);
  }
}

// Helps with another thread's published last block until none of its panels is left.
void help_tail(const GemmUkernel& uk, GemmTail& t, float alpha, const GemmASource& a, float* C, int64_t ldc) {
  // Spin a little, then yield: with more threads than cores (e.g. under mpirun) the owner may need this core.
  for (int spins = 0; !t.published.load(std::memory_order_acquire); ++spins) {
    if (t.finished.load(std::memory_order_acquire)) return;
    if (spins < 4096)
      __builtin_ia32_pause();
    else
      std::this_thread::yield();
  }
  float* pa = workspace(WorkspaceSlot::gemm_a, static_cast<size_t>(uk.mr * t.kc));
  run_tail(uk, t, false, alpha, a, C, ldc, pa);
}

// One thread's share: rows [i_begin, i_end) x columns [j_begin, j_end) of C, all of K. With `tail`, its last
// (jc, pc) block is published there and shared panel by panel (GemmTail); the caller marks it finished.
void gemm_serial(const GemmUkernel& uk, int64_t i_begin, int64_t i_end, int64_t j_begin, int64_t j_end,
                 int64_t K, float alpha, const GemmASource& a, const GemmBSource& b, float beta, float* C,
                 int64_t ldc, GemmTail* tail = nullptr) {
  const int MR = uk.mr, NR = uk.nr;
  const int64_t KC = std::min<int64_t>(uk.kc, K);
  const int64_t MC = std::min<int64_t>(uk.mc, round_up(i_end - i_begin, MR));
  const int64_t NC = std::min<int64_t>(uk.nc, round_up(j_end - j_begin, NR));
  float* pa = workspace(WorkspaceSlot::gemm_a, static_cast<size_t>(MC * KC));
  float* pb = workspace(WorkspaceSlot::gemm_b, static_cast<size_t>(NC * KC));
  // Shared only when the last block is not the whole range: where it is, a helper would read all of the
  // owner's B block for a panel or two, which costs more than it saves (docs/kernels.md, section 3).
  GemmTail* share = (j_end - j_begin + NC - 1) / NC * ((K + KC - 1) / KC) >= 2 ? tail : nullptr;
  for (int64_t jc = j_begin; jc < j_end; jc += NC) {
    const int64_t nc = std::min(NC, j_end - jc);
    for (int64_t pc = 0; pc < K; pc += KC) {
      const int64_t kc = std::min(KC, K - pc);
      const float beta_eff = pc == 0 ? beta : 1.f;
      b.pack(pb, pc, kc, jc, nc, NR);
      if (share && jc + nc >= j_end && pc + kc >= K) {
        share->pb = pb;
        share->i_begin = i_begin;
        share->i_end = i_end;
        share->jc = jc;
        share->nc = nc;
        share->pc = pc;
        share->kc = kc;
        share->beta = beta_eff;
        share->range.store(static_cast<uint64_t>((i_end - i_begin + MR - 1) / MR), std::memory_order_relaxed);
        share->published.store(true, std::memory_order_release);
        run_tail(uk, *share, true, alpha, a, C, ldc, pa);
        break;
      }
      for (int64_t ic = i_begin; ic < i_end; ic += MC) {
        const int64_t mc = std::min(MC, i_end - ic);
        const float* pa_blk = a.packed(ic, pc, kc);
        const bool in_place = pa_blk != nullptr;
        if (!in_place) {
          a.pack(pa, ic, mc, pc, kc, MR);
          pa_blk = pa;
        }
        for (int64_t ir = 0; ir < mc; ir += MR)
          gemm_panel(uk, std::min<int64_t>(MR, mc - ir), pa_blk + ir * kc, pb, nc, kc, alpha, beta_eff,
                     C + (ic + ir) * ldc + jc, ldc, in_place && ic + ir + MR < i_end);
      }
    }
  }
}

// Operand A packed in full once, shared by the threads: the block of depth [p0, p0+kc) starts at buf + p0 *
// mpad (every earlier block is KC deep) and holds round_up(M, MR) rows in MR-row panels, row i0's at + i0 *
// kc.
class PackedASource final : public GemmASource {
 public:
  PackedASource(const float* buf, int64_t mpad) : buf_(buf), mpad_(mpad) {}
  void pack(float* dst, int64_t i0, int64_t mc, int64_t p0, int64_t kc, int mr) const override {
    std::memcpy(dst, packed(i0, p0, kc), sizeof(float) * static_cast<size_t>(round_up(mc, mr) * kc));
  }
  const float* packed(int64_t i0, int64_t p0, int64_t kc) const override {
    return buf_ + p0 * mpad_ + i0 * kc;
  }

 private:
  const float* buf_;
  int64_t mpad_;
};

// A is packed once per NC block of columns of each thread's share; when that adds up to three or more passes
// over an A of at least kPrepackMinA floats, packing it once up front (in parallel) is cheaper; at two passes
// it loses (measured: docs/kernels.md, section 3, KernelTuning::gemm_prepack).
constexpr int64_t kPrepackMinA = int64_t{64} << 10;

int64_t a_pack_passes(const GemmUkernel& uk, int64_t N, int64_t chunk, bool split_n) {
  const auto blocks = [&](int64_t width) {
    const int64_t nc = std::min<int64_t>(uk.nc, round_up(width, uk.nr));
    return (width + nc - 1) / nc;
  };
  if (!split_n) return blocks(N);
  int64_t passes = 0;
  for (int64_t lo = 0; lo < N; lo += chunk) passes += blocks(std::min(chunk, N - lo));
  return passes;
}

// Whether the threads split N (each packs all of A and its share of B; the usual choice where N >= M) or M
// (each packs its rows of A once per NC block, and all of B). A split over N gives each thread a range of the
// columns of every row of C, which costs where
// - rows of C are not a multiple of 64 bytes apart (or C is not 64-byte aligned): the threads' ranges then
// meet
//   inside a cache line in some rows, and both threads write that line;
// - rows are a multiple of a large power of two apart (4 KiB at 1024 floats): a thread's part of every row
// then
//   falls into the same fraction of the L2's sets (with rows S bytes apart and W bytes of each, all sets iff
//   W >= gcd(S, kL2SetPeriod)), and its C tiles crowd the packed B block out of them.
// There M is split instead, if it has at least kMinPanelsToSplitM panels a thread and N < 2M (beyond, each
// thread's packing of all of B costs more) - for the set aliasing only where the split over N would pack A
// per block. Where the split over N is kept although its ranges conflict (N >= 2M, or too few panels to split
// M), the product runs into a staging copy of C whose rows are on lines and an odd number of lines apart, if
// the depth is at least kStageMinK (one copy of M x N, two with beta != 0, against 2 M N K flops) and the
// ranges are whole lines (else they would share lines in the copy too). The shapes and figures that set these
// rules: docs/kernels.md, "Thread split of C".
constexpr int64_t kL2SetPeriod = int64_t{64} << 10;  // bytes: this machine's 1 MiB, 16-way L2
constexpr int64_t kMinPanelsToSplitM = 16;           // MR-row panels a thread, at least
constexpr int64_t kStageMinK = 2048;
enum class GemmSplit { n, n_staged, m };

// Whether the driver packs A once up front for a split over N (split_n) or M into `chunk`-wide ranges.
bool prepacks_a(const GemmUkernel& uk, int64_t M, int64_t N, int64_t K, bool a_given_packed, bool split_n,
                int64_t chunk) {
  return kernel_tuning().gemm_prepack && !a_given_packed && M * K >= kPrepackMinA &&
         a_pack_passes(uk, N, chunk, split_n) >= 3;
}

// Whether the threads' column ranges (range_bytes of each row) of a split over N conflict in C (both ways
// above); the set aliasing only where the split over N would pack A per block (a_once_if_split_n: it reads A
// packed once, given so or packed up front).
bool n_ranges_conflict(int64_t range_bytes, const float* C, int64_t ldc, bool a_once_if_split_n) {
  const int64_t row_bytes = ldc * static_cast<int64_t>(sizeof(float));
  const bool shared_lines = row_bytes % 64 != 0 || reinterpret_cast<uintptr_t>(C) % 64 != 0;
  const bool set_aliasing = range_bytes < std::gcd(row_bytes, kL2SetPeriod);
  return shared_lines || (set_aliasing && !a_once_if_split_n);
}

// The split of a threaded product (a_given_packed: A's source hands out packed blocks).
GemmSplit split_for(const GemmUkernel& uk, int64_t M, int64_t N, int64_t K, const float* C, int64_t ldc,
                    int threads, bool a_given_packed) {
  const int64_t panels = (M + uk.mr - 1) / uk.mr;
  if (N < M && panels >= threads) return GemmSplit::m;
  const int64_t chunk_n = round_up((N + threads - 1) / threads, uk.nr);
  const int64_t range_bytes = chunk_n * static_cast<int64_t>(sizeof(float));
  const bool a_once = a_given_packed || prepacks_a(uk, M, N, K, false, true, chunk_n);
  if (!n_ranges_conflict(range_bytes, C, ldc, a_once)) return GemmSplit::n;
  if (N < 2 * M && panels >= kMinPanelsToSplitM * threads) return GemmSplit::m;
  return K >= kStageMinK && range_bytes % 64 == 0 ? GemmSplit::n_staged : GemmSplit::n;
}

}  // namespace

void MatrixASource::pack(float* dst, int64_t i0, int64_t mc, int64_t p0, int64_t kc, int mr) const {
  fn_(dst, a_, lda_, trans_, i0, mc, p0, kc, mr);
}
void MatrixBSource::pack(float* dst, int64_t p0, int64_t kc, int64_t j0, int64_t nc, int nr) const {
  fn_(dst, b_, ldb_, trans_, p0, kc, j0, nc, nr);
}

namespace {
// gemm_driver; may_stage: false inside the staged call (its C needs no staging, and a tiny N could still look
// conflicting).
void gemm_run(const GemmUkernel& uk, int64_t M, int64_t N, int64_t K, float alpha, const GemmASource& a,
              const GemmBSource& b, float beta, float* C, int64_t ldc, bool threaded, bool may_stage) {
  if (M <= 0 || N <= 0) return;
  if (K <= 0 || alpha == 0.f) {
    for (int64_t i = 0; i < M; ++i)
      for (int64_t j = 0; j < N; ++j) C[i * ldc + j] = beta == 0.f ? 0.f : beta * C[i * ldc + j];
    return;
  }
  const int threads = threaded && !in_parallel_region() ? num_threads() : 1;
  const double work = static_cast<double>(M) * N * K;
  const bool serial = threads <= 1 || work < 64.0 * 64 * 64;
  // Split M or N (split_for) into one contiguous range per thread, aligned to the tile, so each thread packs
  // its own operand blocks and no synchronisation is needed inside the blocked loops.
  const bool a_given_packed = a.packed(0, 0, std::min<int64_t>(uk.kc, K)) != nullptr;
  const GemmSplit how = serial ? GemmSplit::n : split_for(uk, M, N, K, C, ldc, threads, a_given_packed);
  if (how == GemmSplit::n_staged && may_stage) {
    // Rows on lines and an odd number of lines apart: no conflict in the nested call. Each row is copied
    // whole, so the result is the same bits as computed in place.
    int64_t ldt = round_up(N, 16);
    if (ldt / 16 % 2 == 0) ldt += 16;
    float* T = workspace(WorkspaceSlot::gemm_c, static_cast<size_t>(M * ldt));
    const auto copy_rows = [&](float* dst, int64_t ldd, const float* src, int64_t lds) {
      parallel_for(0, M, 16, [&](int64_t r0, int64_t r1) {
        for (int64_t r = r0; r < r1; ++r)
          std::memcpy(dst + r * ldd, src + r * lds, sizeof(float) * static_cast<size_t>(N));
      });
    };
    if (beta != 0.f) copy_rows(T, ldt, C, ldc);
    gemm_run(uk, M, N, K, alpha, a, b, beta, T, ldt, threaded, false);
    copy_rows(C, ldc, T, ldt);
    return;
  }
  const bool split_n = how != GemmSplit::m;
  const int64_t extent = split_n ? N : M;
  const int64_t tile = split_n ? uk.nr : uk.mr;
  const int64_t chunk = serial ? N : round_up((extent + threads - 1) / threads, tile);
  const int64_t parts = (extent + chunk - 1) / chunk;
  const auto run = [&](const GemmASource& src) {
    if (serial) {
      gemm_serial(uk, 0, M, 0, N, K, alpha, src, b, beta, C, ldc);
      return;
    }
    std::vector<GemmTail> tails(static_cast<size_t>(parts));
    parallel_for(0, parts, 1, [&](int64_t t0, int64_t t1) {
      // Each part is marked finished as soon as it is done, and the rest of this chunk's when one throws (the
      // later ones then never start), so that no helper waits for a block never published (parallel_for
      // rethrows the exception on the calling thread).
      struct Finisher {
        std::vector<GemmTail>& tails;
        int64_t next, end;
        void upto(int64_t t) {
          for (; next < t; ++next)
            tails[static_cast<size_t>(next)].finished.store(true, std::memory_order_release);
        }
        ~Finisher() { upto(end); }
      } finisher{tails, t0, t1};
      for (int64_t t = t0; t < t1; ++t) {
        const int64_t lo = t * chunk, hi = std::min(extent, lo + chunk);
        GemmTail* tail = kernel_tuning().gemm_tail_sharing ? &tails[static_cast<size_t>(t)] : nullptr;
        if (split_n)
          gemm_serial(uk, 0, M, lo, hi, K, alpha, src, b, beta, C, ldc, tail);
        else
          gemm_serial(uk, lo, hi, 0, N, K, alpha, src, b, beta, C, ldc, tail);
        finisher.upto(t + 1);
      }
      // Then help the others finish (their last blocks, from the bottom).
      if (kernel_tuning().gemm_tail_sharing)
        for (int64_t k = 1; k < parts; ++k)
          help_tail(uk, tails[static_cast<size_t>((t1 - 1 + k) % parts)], alpha, src, C, ldc);
    });
  };
  if (!prepacks_a(uk, M, N, K, a_given_packed, split_n, chunk)) {
    run(a);
    return;
  }
  // Pack A once, in MR-row panels of KC-deep blocks, then let every thread read it in place.
  const int64_t KC = std::min<int64_t>(uk.kc, K), mpad = round_up(M, uk.mr);
  const int64_t row_step = std::min<int64_t>(round_up(uk.mc, uk.mr), mpad);
  const int64_t kblocks = (K + KC - 1) / KC, mblocks = (mpad + row_step - 1) / row_step;
  float* buf = workspace(WorkspaceSlot::gemm_a_all, static_cast<size_t>(mpad * K));
  const auto pack_blocks = [&](int64_t q0, int64_t q1) {
    for (int64_t q = q0; q < q1; ++q) {
      const int64_t pc = q / mblocks * KC, i0 = q % mblocks * row_step, kc = std::min(KC, K - pc);
      a.pack(buf + pc * mpad + i0 * kc, i0, std::min(row_step, M - i0), pc, kc, uk.mr);
    }
  };
  if (serial)
    pack_blocks(0, kblocks * mblocks);
  else
    parallel_for(0, kblocks * mblocks, 1, pack_blocks);
  run(PackedASource(buf, mpad));
}
}  // namespace

void gemm_driver(const GemmUkernel& uk, int64_t M, int64_t N, int64_t K, float alpha, const GemmASource& a,
                 const GemmBSource& b, float beta, float* C, int64_t ldc, bool threaded) {
  gemm_run(uk, M, N, K, alpha, a, b, beta, C, ldc, threaded, true);
}

int64_t gemm_tail_panels_helped() { return g_tail_panels_helped.load(std::memory_order_relaxed); }

bool gemm_splits_over_n(Isa isa, int64_t M, int64_t N, int64_t K, const float* C, int64_t ldc, int threads) {
  return split_for(gemm_ukernel(isa), M, N, K, C, ldc, threads, false) != GemmSplit::m;
}
bool gemm_stages_c(Isa isa, int64_t M, int64_t N, int64_t K, const float* C, int64_t ldc, int threads) {
  return split_for(gemm_ukernel(isa), M, N, K, C, ldc, threads, false) == GemmSplit::n_staged;
}

void set_gemm_blocking(Isa isa, int64_t mc, int64_t kc, int64_t nc) {
  GemmUkernel& uk = mutable_gemm_ukernel(isa);
  KG_CHECK(mc >= uk.mr && mc % uk.mr == 0 && nc >= uk.nr && nc % uk.nr == 0 && kc >= 1,
           "set_gemm_blocking: mc must be a multiple of ", uk.mr, ", nc of ", uk.nr, ", kc >= 1; got mc=", mc,
           " kc=", kc, " nc=", nc);
  uk.mc = mc;
  uk.kc = kc;
  uk.nc = nc;
}

namespace {

// C = alpha * A * B^T + beta * C on the dot kernel. Depth parts of a fixed length (not one per thread),
// summed in order, so the result does not depend on the thread count; threads take (part, 4-row block) items.
constexpr int64_t kDotPart = 4096;
void gemm_dot(const GemmUkernel& uk, int64_t M, int64_t N, int64_t K, float alpha, const float* A,
              int64_t lda, const float* B, int64_t ldb, float beta, float* C, int64_t ldc) {
  const int64_t parts = (K + kDotPart - 1) / kDotPart, row_blocks = (M + 3) / 4, mn = M * N;
  // The partial sums (at most parts * kDotMaxC floats) in the calling thread's packing workspace: the dot
  // kernel packs nothing, and the threads only write their own (part, row block) rows of it.
  float* acc = workspace(WorkspaceSlot::gemm_a, static_cast<size_t>(parts * mn));
  std::fill(acc, acc + parts * mn, 0.f);
  parallel_for(0, parts * row_blocks, 1, [&](int64_t q0, int64_t q1) {
    for (int64_t q = q0; q < q1; ++q) {
      const int64_t part = q / row_blocks, i0 = (q % row_blocks) * 4, p0 = part * kDotPart;
      uk.dot(std::min<int64_t>(4, M - i0), N, std::min(kDotPart, K - p0), A + i0 * lda + p0, lda, B + p0, ldb,
             acc + part * mn + i0 * N, N);
    }
  });
  for (int64_t part = 1; part < parts; ++part)
    for (int64_t e = 0; e < mn; ++e) acc[e] += acc[part * mn + e];
  for (int64_t i = 0; i < M; ++i)
    for (int64_t j = 0; j < N; ++j) {
      float& c = C[i * ldc + j];
      const float v = alpha * acc[i * N + j];
      c = beta == 0.f ? v : v + beta * c;
    }
}

// The dot kernel wins where C is small and the depth long: the packed GEMM's 14 x 32 tile is then mostly
// padding and every packed element is used by few FMAs. Measured: docs/benchmarks.md (2026-12-21).
bool use_dot(const GemmUkernel& uk, bool trans_a, bool trans_b, int64_t M, int64_t N, int64_t K) {
  return uk.dot && kernel_tuning().gemm_dot && !trans_a && trans_b && M * N <= kDotMaxC && K >= kDotMinK;
}

void sgemm_with(Isa isa, bool trans_a, bool trans_b, int64_t M, int64_t N, int64_t K, float alpha,
                const float* A, int64_t lda, const float* B, int64_t ldb, float beta, float* C, int64_t ldc) {
  const GemmUkernel& uk = gemm_ukernel(isa);
  if (M > 0 && N > 0 && alpha != 0.f && use_dot(uk, trans_a, trans_b, M, N, K)) {
    gemm_dot(uk, M, N, K, alpha, A, lda, B, ldb, beta, C, ldc);
    return;
  }
  const MatrixASource as(A, lda, trans_a, uk.pack_a);
  const MatrixBSource bs(B, ldb, trans_b, uk.pack_b);
  gemm_driver(uk, M, N, K, alpha, as, bs, beta, C, ldc, true);
}
}  // namespace

void sgemm_scalar(bool trans_a, bool trans_b, int64_t M, int64_t N, int64_t K, float alpha, const float* A,
                  int64_t lda, const float* B, int64_t ldb, float beta, float* C, int64_t ldc) {
  sgemm_with(Isa::scalar, trans_a, trans_b, M, N, K, alpha, A, lda, B, ldb, beta, C, ldc);
}
void sgemm_avx2(bool trans_a, bool trans_b, int64_t M, int64_t N, int64_t K, float alpha, const float* A,
                int64_t lda, const float* B, int64_t ldb, float beta, float* C, int64_t ldc) {
  sgemm_with(Isa::avx2, trans_a, trans_b, M, N, K, alpha, A, lda, B, ldb, beta, C, ldc);
}
void sgemm_avx512(bool trans_a, bool trans_b, int64_t M, int64_t N, int64_t K, float alpha, const float* A,
                  int64_t lda, const float* B, int64_t ldb, float beta, float* C, int64_t ldc) {
  sgemm_with(Isa::avx512, trans_a, trans_b, M, N, K, alpha, A, lda, B, ldb, beta, C, ldc);
}

}  // namespace kg::kernels_detail
