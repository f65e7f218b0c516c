// The one dispatch point: runtime ISA selection (cpuid + xgetbv: the OS must save the wide registers), the
// KG_ISA override, and every kernel table — per ISA the KernelTable (elementwise, activations, reductions,
// row kernels, sgemm) and the GEMM micro-kernel with its packing, dot, conv-row and Winograd kernels — each
// filled once by the ISA files' fill functions (kernel_abi.h; XNNPACK init_*_config style, no static
// registration, which a static library could drop).
#include <cpuid.h>

#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <mutex>

#include "core/check.h"
#include "core/kernels/gemm.h"
#include "core/kernels/kernel_abi.h"
#include "core/kernels/kernels.h"
#include "core/kernels/tuning.h"

namespace kg {
namespace {

uint64_t read_xcr0() {
  uint32_t lo = 0, hi = 0;
  __asm__ volatile("xgetbv" : "=a"(lo), "=d"(hi) : "c"(0));
  return (static_cast<uint64_t>(hi) << 32) | lo;
}

// The best ISA this CPU and OS support, ignoring the build and KG_ISA.
Isa cpu_isa() {
  unsigned eax = 0, ebx = 0, ecx = 0, edx = 0;
  if (!__get_cpuid(1, &eax, &ebx, &ecx, &edx)) return Isa::scalar;
  const bool osxsave = ecx & (1u << 27), avx = ecx & (1u << 28), fma = ecx & (1u << 12);
  if (!osxsave || !avx) return Isa::scalar;
  const uint64_t xcr0 = read_xcr0();
  const bool os_ymm = (xcr0 & 0x6) == 0x6;    // SSE + AVX state
  const bool os_zmm = (xcr0 & 0xe6) == 0xe6;  // + opmask, ZMM_Hi256, Hi16_ZMM
  if (__get_cpuid_max(0, nullptr) < 7) return Isa::scalar;
  __cpuid_count(7, 0, eax, ebx, ecx, edx);
  const bool avx2 = ebx & (1u << 5);
  const bool avx512f = ebx & (1u << 16), avx512dq = ebx & (1u << 17), avx512bw = ebx & (1u << 30),
             avx512vl = ebx & (1u << 31);
  if (os_zmm && avx2 && fma && avx512f && avx512dq && avx512bw && avx512vl) return Isa::avx512;
  if (os_ymm && avx2 && fma) return Isa::avx2;
  return Isa::scalar;
}

bool built_with(Isa isa) {
  switch (isa) {
    case Isa::scalar: return true;
#ifdef KG_HAVE_AVX2_KERNELS
    case Isa::avx2: return true;
#endif
#ifdef KG_HAVE_AVX512_KERNELS
    case Isa::avx512: return true;
#endif
    default: return false;
  }
}

Isa compute_best_supported() {
  const Isa cpu = cpu_isa();
  for (int i = static_cast<int>(cpu); i > 0; --i)
    if (built_with(static_cast<Isa>(i))) return static_cast<Isa>(i);
  return Isa::scalar;
}

// Computed once: cpuid traps to the hypervisor on a VM (microseconds), and kernels_for() asks on every call.
Isa best_supported() {
  static const Isa best = compute_best_supported();
  return best;
}

Isa compute_detected() {
  const Isa best = best_supported();
  const char* env = std::getenv("KG_ISA");
  if (!env || !*env) return best;
  Isa want;
  if (std::strcmp(env, "scalar") == 0)
    want = Isa::scalar;
  else if (std::strcmp(env, "avx2") == 0)
    want = Isa::avx2;
  else if (std::strcmp(env, "avx512") == 0)
    want = Isa::avx512;
  else {
    std::fprintf(stderr, "kgpose: ignoring KG_ISA=%s (expected scalar, avx2 or avx512); using %s\n", env,
                 isa_name(best));
    return best;
  }
  if (static_cast<int>(want) > static_cast<int>(best)) {
    std::fprintf(stderr, "kgpose: KG_ISA=%s is not supported by this CPU or build; using %s\n", env,
                 isa_name(best));
    return best;
  }
  return want;
}

struct Tables {
  KernelTable t[3];
  kernels_detail::GemmUkernel gemm[3];
  kernels_detail::ConvUkernels conv[3];
  // Only ISAs this CPU runs are filled: even a fill function, compiled with ISA flags, may use wide stores.
  Tables() {
    using namespace kernels_detail;
    const int best = static_cast<int>(best_supported());
    (void)best;
    // Elementwise, activation, reduction and row kernels: every table starts from ref and is overwritten by
    // each ISA up to its own.
    for (int i = 0; i < 3; ++i) {
      fill_elementwise_ref(t[i]);
      fill_select_ref(t[i]);
      fill_norm_ref(t[i]);
      t[i].isa = Isa::scalar;
      t[i].sgemm = &sgemm_scalar;
    }
#ifdef KG_HAVE_AVX2_KERNELS
    for (int i = 1; i <= best; ++i) {
      fill_elementwise_avx2(t[i]);
      fill_norm_avx2(t[i]);
      t[i].isa = Isa::avx2;
      t[i].sgemm = &sgemm_avx2;
    }
#endif
#ifdef KG_HAVE_AVX512_KERNELS
    if (best >= 2) {
      fill_elementwise_avx512(t[2]);
      fill_select_avx512(t[2]);
      fill_norm_avx512(t[2]);
      t[2].isa = Isa::avx512;
      t[2].sgemm = &sgemm_avx512;
    }
#endif
    // GEMM micro-kernels, one per ISA, with their packing and dot kernels; the convolution kernels beside
    // them.
    fill_gemm_scalar(gemm[0]);
    fill_pack_scalar(gemm[0]);
#ifdef KG_HAVE_AVX2_KERNELS
    if (best >= 1) {
      fill_gemm_avx2(gemm[1]);
      fill_pack_avx2(gemm[1]);
    }
#endif
#ifdef KG_HAVE_AVX512_KERNELS
    if (best >= 2) {
      fill_gemm_avx512(gemm[2]);
      fill_pack_avx512(gemm[2]);
      fill_gemm_dot_avx512(gemm[2]);
      fill_conv_rows_avx512(conv[2]);
      fill_winograd_avx512(conv[2]);
    }
#endif
    for (int i = 0; i < 3; ++i) gemm[i].isa = static_cast<Isa>(i);
  }
};
// Mutable only through tuning.h (benchmarks swap GEMM tiles and blocking); the ops see it as const.
Tables& tables() {
  static Tables tables;  // thread-safe initialisation (C++11 magic statics)
  return tables;
}

}  // namespace

const char* isa_name(Isa isa) {
  switch (isa) {
    case Isa::scalar: return "scalar";
    case Isa::avx2: return "avx2";
    case Isa::avx512: return "avx512";
  }
  return "unknown";
}

Isa detected_isa() {
  static const Isa isa = compute_detected();
  return isa;
}

bool isa_supported(Isa isa) {
  const int i = static_cast<int>(isa);
  return i >= 0 && i <= static_cast<int>(best_supported());
}

const KernelTable& kernels() { return tables().t[static_cast<int>(detected_isa())]; }

const KernelTable& kernels_for(Isa isa) {
  KG_CHECK(isa_supported(isa), "kernels_for: ISA ", isa_name(isa),
           " is not supported by this CPU or build (best: ", isa_name(best_supported()), ")");
  return tables().t[static_cast<int>(isa)];
}

namespace kernels_detail {

const GemmUkernel& gemm_ukernel(Isa isa) { return mutable_gemm_ukernel(isa); }

GemmUkernel& mutable_gemm_ukernel(Isa isa) {
  KG_CHECK(isa_supported(isa), "gemm_ukernel: ISA ", isa_name(isa),
           " is not supported by this CPU or build (best: ", isa_name(best_supported()), ")");
  return tables().gemm[static_cast<int>(isa)];
}

const ConvUkernels& conv_ukernels(Isa isa) {
  KG_CHECK(isa_supported(isa), "conv_ukernels: ISA ", isa_name(isa),
           " is not supported by this CPU or build");
  return tables().conv[static_cast<int>(isa)];
}

}  // namespace kernels_detail

}  // namespace kg
