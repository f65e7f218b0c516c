// Generator: determinism, state round trip, derived streams, distribution sanity.
#include "core/random.h"

#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <map>
#include <vector>

#include "core/check.h"
#include "core/tensor.h"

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

// kg::shuffle must keep the draw order of the hand-written loops it replaced (so datasets, batch orders and
// point samples stay as they were): swap(v[i-1], v[randint(i)]) for i = n .. 2, and randperm(n) is it on
// 0..n-1.
TEST(Random, ShuffleKeepsTheFisherYatesDrawOrderOfRandperm) {
  for (int n : {0, 1, 2, 5, 33}) {
    std::vector<int64_t> ref(static_cast<size_t>(n)), got(static_cast<size_t>(n));
    for (int i = 0; i < n; ++i) ref[static_cast<size_t>(i)] = got[static_cast<size_t>(i)] = i;
    Generator a(11), b(11);
    for (size_t i = ref.size(); i > 1; --i) std::swap(ref[i - 1], ref[a.randint(i)]);
    shuffle(got.begin(), got.end(), b);
    EXPECT_EQ(got, ref) << "n = " << n;
    EXPECT_TRUE(a == b) << "n = " << n << ": a different number of draws";
    Generator c(11);
    EXPECT_EQ(randperm(n, c).to_vector<int64_t>(), ref) << "n = " << n;
  }
}

TEST(Random, ShuffleDrawsEveryPermutationAboutEquallyOften) {
  Generator g(5);
  std::map<std::array<int, 3>, int> counts;
  for (int t = 0; t < 6000; ++t) {
    std::array<int, 3> v = {0, 1, 2};
    shuffle(v.begin(), v.end(), g);
    ++counts[v];
  }
  ASSERT_EQ(counts.size(), 6u);
  for (const auto& [perm, c] : counts) EXPECT_NEAR(c, 1000, 150);
}

}  // namespace
}  // namespace kg
