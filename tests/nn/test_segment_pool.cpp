// Segment pooling: values against a naive loop (with and without the background segment), f64 gradchecks
// (non-contiguous input), gradient routing of the max, errors.
#include "nn/kgpose/segment_pool.h"

#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "core/check.h"
#include "core/ops.h"
#include "core/random.h"
#include "test_util.h"

namespace kg::nn::kgpose {
namespace {

Tensor naive_segment_pool(const Tensor& feats, const Tensor& labels, int64_t C, bool include_bg) {
  const int64_t B = feats.size(0), D = feats.size(1), N = feats.size(2);
  const auto f = feats.contiguous().to_vector<double>();
  const auto l = labels.to_vector<int64_t>();
  std::vector<double> out(static_cast<size_t>(B * 3 * D * N), 0.0);
  for (int64_t b = 0; b < B; ++b)
    for (int64_t d = 0; d < D; ++d)
      for (int64_t n = 0; n < N; ++n) {
        const int64_t c = l[static_cast<size_t>(b * N + n)];
        const double self = f[static_cast<size_t>((b * D + d) * N + n)];
        out[static_cast<size_t>((b * 3 * D + d) * N + n)] = self;
        if (!include_bg && c == 0) continue;
        double s = 0, mx = -INFINITY;
        int64_t cnt = 0;
        for (int64_t m = 0; m < N; ++m)
          if (l[static_cast<size_t>(b * N + m)] == c) {
            const double v = f[static_cast<size_t>((b * D + d) * N + m)];
            s += v;
            mx = std::max(mx, v);
            ++cnt;
          }
        out[static_cast<size_t>((b * 3 * D + D + d) * N + n)] = s / static_cast<double>(cnt);
        out[static_cast<size_t>((b * 3 * D + 2 * D + d) * N + n)] = mx;
      }
  (void)C;
  return from_vector(out, {B, 3 * D, N});
}

Tensor random_labels(int64_t B, int64_t N, int64_t C, Generator& gen) {
  std::vector<int64_t> v(static_cast<size_t>(B * N));
  for (auto& x : v) x = static_cast<int64_t>(gen.randint(static_cast<uint64_t>(C)));
  return from_vector(v, {B, N});
}

TEST(KgSegmentPool, MatchesNaiveLoop) {
  Generator gen(1);
  const Tensor f = randn({2, 5, 60}, gen);
  const Tensor l = random_labels(2, 60, 6, gen);  // some classes may be empty in a sample
  for (bool bg : {true, false}) {
    const Tensor out = segment_pool(f, l, 22, bg);
    ASSERT_EQ(out.shape(), (Shape{2, 15, 60}));
    EXPECT_TRUE(test::all_close(out.to(DType::f64), naive_segment_pool(f, l, 22, bg), 1e-5, 1e-6))
        << "bg " << bg;
  }
}

TEST(KgSegmentPool, GradcheckF64NonContiguous) {
  Generator gen(2);
  const Tensor stored = randn({2, 12, 3}, gen, 0.0, 1.0, DType::f64).set_requires_grad(true);  // (B, N, D)
  const Tensor l = from_vector(std::vector<int64_t>{0, 1, 1, 2, 2, 2, 0, 3, 1, 3, 0, 2,        //
                                                    2, 2, 0, 0, 1, 1, 1, 3, 3, 0, 2, 1},
                               {2, 12});
  for (bool bg : {true, false}) {
    auto fn = [&](const std::vector<Tensor>& v) { return segment_pool(v[0].permute({0, 2, 1}), l, 4, bg); };
    EXPECT_TRUE(test::gradcheck_ok(fn, {stored})) << "bg " << bg;
  }
}

TEST(KgSegmentPool, MaxGradientGoesToArgMax) {
  // One channel, one segment {0, 1, 2}; point 3 is background (excluded).
  Tensor f = from_vector({1.0f, 5.0f, 2.0f, 9.0f}, {1, 1, 4}).set_requires_grad(true);
  const Tensor l = from_vector(std::vector<int64_t>{1, 1, 1, 0}, {1, 4});
  const Tensor out = segment_pool(f, l, 2, false);
  // d/df of the sum of the max channel: 3 members all read the max at point 1; background gets 0.
  sum(out.slice(1, 2, 3)).backward();
  EXPECT_EQ(f.grad().to_vector<float>(), (std::vector<float>{0, 3, 0, 0}));
  EXPECT_EQ(out.slice(1, 2, 3).contiguous().to_vector<float>(), (std::vector<float>{5, 5, 5, 0}));
  EXPECT_EQ(out.slice(1, 1, 2).contiguous().to_vector<float>(),
            (std::vector<float>{8.f / 3, 8.f / 3, 8.f / 3, 0}));
}

TEST(KgSegmentPool, BadInputsThrow) {
  Generator gen(3);
  const Tensor f = randn({1, 2, 4}, gen);
  EXPECT_THROW(segment_pool(f, from_vector(std::vector<int64_t>{0, 1, 5, 1}, {1, 4}), 5), Error);  // label 5
  EXPECT_THROW(segment_pool(f, from_vector(std::vector<int64_t>{0, -1, 1, 1}, {1, 4}), 5),
               Error);  // label -1
  EXPECT_THROW(segment_pool(f, zeros({1, 3}, DType::i64), 5), Error);
  EXPECT_THROW(segment_pool(f, zeros({1, 4}, DType::f32), 5), Error);
  EXPECT_THROW(segment_pool(randn({2, 4}, gen), zeros({2, 4}, DType::i64), 5), Error);
  EXPECT_THROW(segment_pool(f, zeros({1, 4}, DType::i64), 0), Error);
}

}  // namespace
}  // namespace kg::nn::kgpose
