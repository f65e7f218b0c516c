// ISA detection, the KG_ISA override (checked in this process and in child processes of this test binary),
// and completeness of every table this CPU supports.
#include <gtest/gtest.h>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>

#include "core/check.h"
#include "core/kernels/kernels.h"
#include "kernel_test_util.h"

namespace kg {
namespace {

TEST(KernelsDispatch, NamesAndScalarAlwaysSupported) {
  EXPECT_STREQ(isa_name(Isa::scalar), "scalar");
  EXPECT_STREQ(isa_name(Isa::avx2), "avx2");
  EXPECT_STREQ(isa_name(Isa::avx512), "avx512");
  EXPECT_TRUE(isa_supported(Isa::scalar));
  // Support is monotone: avx512 implies avx2.
  if (isa_supported(Isa::avx512)) {
    EXPECT_TRUE(isa_supported(Isa::avx2));
  }
}

TEST(KernelsDispatch, TablesCompleteAndLabelled) {
  for (Isa isa : test::kAllIsas) {
    if (!isa_supported(isa)) {
      EXPECT_THROW(kernels_for(isa), Error);
      continue;
    }
    const KernelTable& t = kernels_for(isa);
    EXPECT_EQ(t.isa, isa);
    const void* entries[] = {
        reinterpret_cast<const void*>(t.add),           reinterpret_cast<const void*>(t.sub),
        reinterpret_cast<const void*>(t.mul),           reinterpret_cast<const void*>(t.div),
        reinterpret_cast<const void*>(t.maximum),       reinterpret_cast<const void*>(t.minimum),
        reinterpret_cast<const void*>(t.add_scalar),    reinterpret_cast<const void*>(t.mul_scalar),
        reinterpret_cast<const void*>(t.axpy),          reinterpret_cast<const void*>(t.neg),
        reinterpret_cast<const void*>(t.exp),           reinterpret_cast<const void*>(t.log),
        reinterpret_cast<const void*>(t.sqrt),          reinterpret_cast<const void*>(t.abs),
        reinterpret_cast<const void*>(t.relu),          reinterpret_cast<const void*>(t.sigmoid),
        reinterpret_cast<const void*>(t.tanh),          reinterpret_cast<const void*>(t.mish),
        reinterpret_cast<const void*>(t.relu_backward), reinterpret_cast<const void*>(t.sigmoid_backward),
        reinterpret_cast<const void*>(t.tanh_backward), reinterpret_cast<const void*>(t.mish_backward),
        reinterpret_cast<const void*>(t.sum),           reinterpret_cast<const void*>(t.max),
        reinterpret_cast<const void*>(t.min),           reinterpret_cast<const void*>(t.sgemm)};
    for (size_t i = 0; i < sizeof(entries) / sizeof(entries[0]); ++i)
      EXPECT_NE(entries[i], nullptr) << isa_name(isa) << " entry " << i;
  }
  // Distinct ISAs get distinct exp kernels (the SIMD tables really are filled from their own files).
  if (isa_supported(Isa::avx2)) {
    EXPECT_NE(kernels_for(Isa::avx2).exp, kernels_for(Isa::scalar).exp);
  }
  if (isa_supported(Isa::avx512)) {
    EXPECT_NE(kernels_for(Isa::avx512).exp, kernels_for(Isa::avx2).exp);
  }
}

// The ISA of this process agrees with KG_ISA (unset: the best supported one). Also the body of the child
// runs.
TEST(KernelsDispatch, DetectedIsaFollowsEnvironment) {
  Isa best = Isa::scalar;
  for (Isa isa : test::kAllIsas)
    if (isa_supported(isa)) best = isa;
  const char* env = std::getenv("KG_ISA");
  Isa want = best;
  if (env && std::strcmp(env, "scalar") == 0) want = Isa::scalar;
  if (env && std::strcmp(env, "avx2") == 0 && isa_supported(Isa::avx2)) want = Isa::avx2;
  EXPECT_EQ(detected_isa(), want) << "KG_ISA=" << (env ? env : "(unset)");
  EXPECT_EQ(kernels().isa, detected_isa());
  std::printf("detected_isa=%s\n", isa_name(detected_isa()));
}

std::string run_child(const std::string& env_value, int* status) {
  return test::run_self("KG_ISA=" + env_value, "KernelsDispatch.DetectedIsaFollowsEnvironment", status);
}

TEST(KernelsDispatch, EnvOverrideInChildProcess) {
  int status = -1;
  std::string out = run_child("scalar", &status);
  EXPECT_EQ(status, 0) << out;
  EXPECT_NE(out.find("detected_isa=scalar"), std::string::npos) << out;
  if (isa_supported(Isa::avx2)) {
    out = run_child("avx2", &status);
    EXPECT_EQ(status, 0) << out;
    EXPECT_NE(out.find("detected_isa=avx2"), std::string::npos) << out;
  }
  // An unknown value warns and falls back to the best ISA.
  out = run_child("bogus", &status);
  EXPECT_EQ(status, 0) << out;
  EXPECT_NE(out.find("ignoring KG_ISA=bogus"), std::string::npos) << out;
}

}  // namespace
}  // namespace kg
