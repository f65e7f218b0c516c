// Thread-count bounds (issue 28, crashes 2): a huge request is a named error, a huge OMP_NUM_THREADS is
// clamped (GOMP_parallel crashed on 100000 threads).
#include <gtest/gtest.h>

#include <omp.h>

#include <atomic>
#include <vector>

#include "core/parallel.h"
#include "core/thread_limit.h"
#include "test_util.h"

namespace kg {
namespace {

using kg::test::error_message;

TEST(ParallelLimits, HugeThreadRequestsAreNamedErrors) {
  const int before = num_threads();
  std::string msg = error_message([] { set_num_threads(100000); });
  EXPECT_NE(msg.find("1.." + std::to_string(kMaxThreads)), std::string::npos) << msg;
  EXPECT_NE(msg.find("100000"), std::string::npos) << msg;
  EXPECT_EQ(num_threads(), before);  // unchanged
  msg = error_message([] { check_thread_count(100000, "--threads"); });
  EXPECT_NE(msg.find("--threads = 100000: expected 0..1024"), std::string::npos) << msg;
  msg = error_message([] { check_thread_count(-2, "--threads"); });
  EXPECT_NE(msg.find("--threads = -2"), std::string::npos) << msg;
  EXPECT_EQ(error_message([] { check_thread_count(0, "--threads"); }), "");
  EXPECT_EQ(error_message([] { check_thread_count(kMaxThreads, "--threads"); }), "");
}

TEST(ParallelLimits, AnOpenMpCountBeyondTheLimitIsClamped) {
  const int before = num_threads();
  omp_set_num_threads(100000);  // what OMP_NUM_THREADS=100000 gives
  EXPECT_EQ(num_threads(), kMaxThreads);
  // A parallel_for still covers its range exactly once (a few chunks: a few threads).
  std::vector<std::atomic<int>> hits(64);
  parallel_for(0, 64, 16, [&](int64_t b, int64_t e) {
    for (int64_t i = b; i < e; ++i) hits[static_cast<size_t>(i)]++;
  });
  for (const auto& h : hits) EXPECT_EQ(h.load(), 1);
  set_num_threads(before);
  EXPECT_EQ(num_threads(), before);
}

}  // namespace
}  // namespace kg
