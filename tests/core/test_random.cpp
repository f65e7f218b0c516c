// Generator: determinism, state round trip, derived streams, distribution sanity.
#include "core/random.h"

#include <gtest/gtest.h>

#include <cmath>

#include "core/check.h"

namespace kg {
namespace {

TEST(Random, SameSeedSameStream) {
  Generator a(42), b(42), c(43);
  for (int i = 0; i < 100; ++i) {
    const uint64_t x = a.next_u64();
    EXPECT_EQ(x, b.next_u64());
    if (i == 0) {
      EXPECT_NE(x, c.next_u64());
    }
  }
}

TEST(Random, StateRoundTripResumesStream) {
  Generator a(7);
  for (int i = 0; i < 10; ++i) a.normal();
  a.normal();  // leaves a cached spare deviate in the state
  Generator b = Generator::from_string(a.to_string());
  EXPECT_EQ(b.seed(), 7u);
  for (int i = 0; i < 50; ++i) EXPECT_EQ(a.normal(), b.normal());
}

TEST(Random, FromStringRejectsGarbage) { EXPECT_THROW(Generator::from_string("12 zz"), Error); }

TEST(Random, DerivedStreamsDependOnlyOnTuple) {
  Generator a = Generator::derive(1, {3, 5});
  Generator b = Generator::derive(1, {3, 5});
  Generator c = Generator::derive(1, {5, 3});
  EXPECT_EQ(a.next_u64(), b.next_u64());
  EXPECT_NE(Generator::derive(1, {3, 5}).next_u64(), c.next_u64());
}

TEST(Random, UniformAndNormalMoments) {
  Generator g(123);
  const int n = 200000;
  double su = 0, sn = 0, sn2 = 0;
  for (int i = 0; i < n; ++i) {
    const double u = g.uniform();
    ASSERT_GE(u, 0.0);
    ASSERT_LT(u, 1.0);
    su += u;
    const double z = g.normal();
    sn += z;
    sn2 += z * z;
  }
  EXPECT_NEAR(su / n, 0.5, 0.005);
  EXPECT_NEAR(sn / n, 0.0, 0.01);
  EXPECT_NEAR(sn2 / n, 1.0, 0.02);
}

TEST(Random, RandintInRangeAndCoversAll) {
  Generator g(9);
  int counts[7] = {0};
  for (int i = 0; i < 7000; ++i) {
    const uint64_t v = g.randint(7);
    ASSERT_LT(v, 7u);
    ++counts[v];
  }
  for (int c : counts) EXPECT_GT(c, 800);
  EXPECT_THROW(g.randint(0), Error);
}

}  // namespace
}  // namespace kg
