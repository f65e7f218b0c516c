// main() of kg_mpi_tests: joins the MPI group, runs the tests on every rank (rank 0 prints the usual
// GoogleTest output, the other ranks only their failures, tagged with the rank), and fails the job when any
// rank failed. Tests must reach every collective on every rank: they use EXPECT_* (not ASSERT_*) before a
// collective, so that a failure on one rank does not leave the others waiting.
#include <gtest/gtest.h>

#include <cstdio>

#include "mpi_test_group.h"

namespace kg::test {
namespace {

train::Distributed* g_group = nullptr;

/// Prints failed assertions of a non-main rank.
class RankFailurePrinter final : public ::testing::EmptyTestEventListener {
 public:
  explicit RankFailurePrinter(int rank) : rank_(rank) {}
  void OnTestPartResult(const ::testing::TestPartResult& r) override {
    if (!r.failed()) return;
    std::fprintf(stderr, "[rank %d] %s:%d: Failure\n%s\n", rank_, r.file_name() ? r.file_name() : "?",
                 r.line_number(), r.summary());
  }

 private:
  int rank_;
};

}  // namespace

train::Distributed& mpi_group() { return *g_group; }

}  // namespace kg::test

int main(int argc, char** argv) {
  kg::train::Distributed dist(argc, argv);
  kg::test::g_group = &dist;
  ::testing::InitGoogleTest(&argc, argv);
  if (!dist.is_main()) {
    ::testing::TestEventListeners& listeners = ::testing::UnitTest::GetInstance()->listeners();
    delete listeners.Release(listeners.default_result_printer());
    listeners.Append(new kg::test::RankFailurePrinter(dist.rank()));
  } else {
    std::printf("kg_mpi_tests: %s\n", dist.description().c_str());
  }
  const int rc = RUN_ALL_TESTS();
  const int64_t failed_ranks = dist.all_reduce_sum(static_cast<int64_t>(rc != 0));
  if (dist.is_main() && failed_ranks > 0)
    std::printf("kg_mpi_tests: %lld rank(s) failed\n", static_cast<long long>(failed_ranks));
  return failed_ranks > 0 ? 1 : 0;
}
