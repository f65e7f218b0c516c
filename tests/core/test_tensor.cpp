// Tensor basics: creation, views without copies, contiguous(), dtype conversion, errors, allocator reuse.
#include "core/tensor.h"

#include <gtest/gtest.h>

#include "core/allocator.h"
#include "core/ops.h"
#include "test_util.h"

namespace kg {
namespace {

TEST(Tensor, CreationAndItem) {
  Tensor z = zeros({2, 3});
  EXPECT_EQ(z.numel(), 6);
  EXPECT_EQ(z.dtype(), DType::f32);
  EXPECT_TRUE(z.is_contiguous());
  EXPECT_EQ(full({}, 2.5).item(), 2.5);
  Tensor a = arange(5);
  EXPECT_EQ(a.dtype(), DType::i64);
  EXPECT_EQ(a.to_vector<int64_t>(), (std::vector<int64_t>{0, 1, 2, 3, 4}));
  EXPECT_THROW(from_vector({1.f, 2.f}, {3}), Error);
  EXPECT_THROW(z.item(), Error);
  EXPECT_THROW(z.data<double>(), Error);
}

TEST(Tensor, ViewsShareStorage) {
  Tensor x = from_vector({0, 1, 2, 3, 4, 5}, {2, 3});
  Tensor t = x.transpose(0, 1);
  EXPECT_EQ(t.shape(), (Shape{3, 2}));
  EXPECT_FALSE(t.is_contiguous());
  EXPECT_EQ(t.to_vector<float>(), (std::vector<float>{0, 3, 1, 4, 2, 5}));
  Tensor s = x.slice(1, 1, 3);
  EXPECT_EQ(s.to_vector<float>(), (std::vector<float>{1, 2, 4, 5}));
  s.data<float>()[0] = 10;  // writes through to x
  EXPECT_EQ(x.to_vector<float>()[1], 10);
  EXPECT_EQ(x.select(0, 1).to_vector<float>(), (std::vector<float>{3, 4, 5}));
  EXPECT_EQ(x.slice(1, 0, 3, 2).to_vector<float>(), (std::vector<float>{0, 2, 3, 5}));
  Tensor e = from_vector({1, 2}, {2, 1}).expand({2, 3});
  EXPECT_EQ(e.strides()[1], 0);
  EXPECT_EQ(e.to_vector<float>(), (std::vector<float>{1, 1, 1, 2, 2, 2}));
  EXPECT_EQ(x.unsqueeze(0).shape(), (Shape{1, 2, 3}));
  EXPECT_EQ(x.unsqueeze(0).squeeze().shape(), (Shape{2, 3}));
  EXPECT_EQ(x.view({3, -1}).shape(), (Shape{3, 2}));
}

TEST(Tensor, ViewOfNonContiguousThrowsReshapeCopies) {
  Tensor x = arange(6).reshape({2, 3}).to(DType::f32);
  Tensor t = x.transpose(0, 1);
  EXPECT_THROW(t.view({6}), Error);
  Tensor r = t.reshape({6});
  EXPECT_TRUE(r.is_contiguous());
  EXPECT_EQ(r.to_vector<float>(), (std::vector<float>{0, 3, 1, 4, 2, 5}));
  // A view that only splits a dim of a permuted tensor is allowed; merging non-adjacent strides is not.
  Tensor y = arange(24).reshape({2, 3, 4}).permute({1, 0, 2});  // (3, 2, 4), strides (4, 12, 1)
  EXPECT_EQ(y.view({3, 2, 2, 2}).strides(), (Shape{4, 12, 2, 1}));
  EXPECT_THROW(y.view({3, 8}), Error);
}

TEST(Tensor, ContiguousOfPermutedMatchesIndexing) {
  Generator g(3);
  Tensor x = randn({3, 4, 5}, g);
  Tensor p = x.permute({2, 0, 1}).contiguous();
  const auto xv = x.to_vector<float>(), pv = p.to_vector<float>();
  for (int a = 0; a < 3; ++a)
    for (int b = 0; b < 4; ++b)
      for (int c = 0; c < 5; ++c)
        EXPECT_EQ(pv[static_cast<size_t>((c * 3 + a) * 4 + b)], xv[static_cast<size_t>((a * 4 + b) * 5 + c)]);
}

TEST(Tensor, DtypeConversion) {
  Tensor x = from_vector({1.5f, -2.25f}, {2});
  Tensor d = x.to(DType::f64);
  EXPECT_EQ(d.dtype(), DType::f64);
  EXPECT_EQ(d.to_vector<double>(), (std::vector<double>{1.5, -2.25}));
  EXPECT_EQ(x.to(DType::i64).to_vector<int64_t>(), (std::vector<int64_t>{1, -2}));
}

TEST(Tensor, BadViewArgumentsThrow) {
  Tensor x = zeros({2, 3});
  EXPECT_THROW(x.permute({0}), Error);
  EXPECT_THROW(x.permute({0, 0}), Error);
  EXPECT_THROW(x.select(0, 2), Error);
  EXPECT_THROW(x.expand({3, 3}), Error);
  EXPECT_THROW(x.reshape({4, -1}), Error);
  EXPECT_THROW(x.transpose(0, 2), Error);
  EXPECT_THROW(Tensor().shape(), Error);
}

TEST(Allocator, ReusesFreedBlocksAndTracksPeak) {
  empty_cache();
  const AllocatorStats before = allocator_stats();
  { Tensor a = empty({1 << 20}); }
  const AllocatorStats mid = allocator_stats();
  { Tensor b = empty({1 << 20}); }
  const AllocatorStats after = allocator_stats();
  EXPECT_EQ(mid.num_os_allocs - before.num_os_allocs, 1);
  EXPECT_EQ(after.num_os_allocs, mid.num_os_allocs);  // the second block came from the cache
  EXPECT_GE(after.peak_in_use_bytes, int64_t{4} << 20);
  EXPECT_EQ(reinterpret_cast<uintptr_t>(empty({17}).raw_data()) % 64, 0u);
}

TEST(Allocator, SizeClassesWasteAtMostAnEighth) {
  for (size_t n : {size_t{1}, size_t{65}, size_t{1000}, size_t{4097}, size_t{123457}, size_t{10000001}}) {
    const size_t c = allocation_size_class(n);
    EXPECT_GE(c, n);
    EXPECT_EQ(c % 64, 0u);
    if (n > 512) {
      EXPECT_LE(static_cast<double>(c), static_cast<double>(n) * 1.125 + 64);
    }
  }
}

}  // namespace
}  // namespace kg
