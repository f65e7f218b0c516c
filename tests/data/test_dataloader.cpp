// DataLoader: seeded repeatability, independence from the worker count, shards, real/synthetic ratio and
// bad-frame skipping.
#include <sys/resource.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <climits>
#include <fstream>
#include <set>

#include <gtest/gtest.h>

#include "core/check.h"
#include "data/dataloader.h"
#include "tiny_dataset.h"

namespace kg::data {
namespace {

namespace fs = std::filesystem;

std::shared_ptr<YcbVideoDataset> tiny_dataset(const fs::path& root, bool augment) {
  DatasetOptions o;
  o.root = root;
  o.image_size = {64, 48};
  o.num_points = 1024;
  o.min_valid_points = 100;
  o.augment = augment;
  return std::make_shared<YcbVideoDataset>(o);
}

std::vector<Batch> run_epoch(DataLoader& dl, int64_t epoch) {
  dl.start_epoch(epoch);
  std::vector<Batch> out;
  while (auto b = dl.next()) out.push_back(std::move(*b));
  return out;
}

class DataLoaderTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() { root_ = new fs::path(testing::make_tiny_root("loader", 4, 4)); }
  static void TearDownTestSuite() { delete root_; }
  static fs::path* root_;
};
fs::path* DataLoaderTest::root_ = nullptr;

TEST_F(DataLoaderTest, SeededLoaderRepeatsItsBatchesWhateverTheWorkerCount) {
  auto ds = tiny_dataset(*root_, true);
  LoaderOptions o;
  o.batch_size = 2;
  o.seed = 123;
  o.num_workers = 2;
  DataLoader a(ds, o);
  o.num_workers = 1;
  o.prefetch_batches = 1;
  DataLoader b(ds, o);
  const auto ea = run_epoch(a, 1), eb = run_epoch(b, 1);
  ASSERT_EQ(ea.size(), 4u);
  ASSERT_EQ(eb.size(), 4u);
  for (size_t i = 0; i < ea.size(); ++i) {
    EXPECT_EQ(ea[i].size, 2);
    EXPECT_EQ(ea[i].ids, eb[i].ids);
    EXPECT_EQ(ea[i].data.points, eb[i].data.points);
    EXPECT_EQ(ea[i].data.rgb, eb[i].data.rgb);
    EXPECT_EQ(ea[i].data.tables.r2p_ds_nei_idx[1].idx, eb[i].data.tables.r2p_ds_nei_idx[1].idx);
    EXPECT_EQ(ea[i].data.targets.kp_targ_ofst, eb[i].data.targets.kp_targ_ofst);
  }
  EXPECT_EQ(ea[0].data.points.size(), 2u * 1024 * 9);
  EXPECT_EQ(ea[0].K.size(), 18u);
  EXPECT_EQ(ea[0].data.tables.cld_nei_idx[0].idx.size(), 2u * 1024 * 16);
  // Another epoch reshuffles; every frame appears once per epoch.
  const auto e2 = run_epoch(a, 2);
  std::multiset<std::string> s1, s2;
  std::vector<std::string> o1, o2;
  for (const auto& bt : ea)
    for (const auto& id : bt.ids) s1.insert(id.rel()), o1.push_back(id.rel());
  for (const auto& bt : e2)
    for (const auto& id : bt.ids) s2.insert(id.rel()), o2.push_back(id.rel());
  EXPECT_EQ(s1, s2);
  EXPECT_EQ(std::set<std::string>(s1.begin(), s1.end()).size(), 8u);
  EXPECT_NE(o1, o2);
}

// The loader threads run `nice` steps below the thread that made the loader (Linux nice is per thread and
// new threads inherit it); 0 keeps its priority; outside [0, 19] is an error.
TEST_F(DataLoaderTest, LoaderThreadsRunBelowTheCallersPriority) {
  auto ds = tiny_dataset(*root_, false);
  errno = 0;
  const int base = getpriority(PRIO_PROCESS, static_cast<id_t>(gettid()));
  ASSERT_EQ(errno, 0);
  for (int nice : {7, 0}) {
    LoaderOptions o;
    o.batch_size = 2;
    o.nice = nice;
    DataLoader dl(ds, o);
    EXPECT_EQ(dl.worker_nice(), INT_MIN);  // no worker has started before the first epoch
    EXPECT_EQ(run_epoch(dl, 0).size(), 4u);
    EXPECT_EQ(dl.worker_nice(), std::min(19, base + nice)) << nice;
  }
  errno = 0;
  EXPECT_EQ(getpriority(PRIO_PROCESS, static_cast<id_t>(gettid())), base);  // the caller's own is unchanged
  LoaderOptions bad;
  bad.nice = 20;
  EXPECT_THROW(DataLoader(ds, bad), kg::Error);
}

TEST_F(DataLoaderTest, ShardsAreDisjointAndCoverTheEpoch) {
  auto ds = tiny_dataset(*root_, false);
  LoaderOptions o;
  o.batch_size = 1;
  o.world_size = 3;
  std::vector<size_t> all;
  for (int r = 0; r < 3; ++r) {
    o.rank = r;
    DataLoader dl(ds, o);
    EXPECT_EQ(dl.num_batches(), 2);  // 8 frames / 3 ranks = 2 each, remainder dropped
    const auto ord = dl.epoch_order(0);
    all.insert(all.end(), ord.begin(), ord.end());
  }
  EXPECT_EQ(std::set<size_t>(all.begin(), all.end()).size(), 6u);
  o.rank = 3;
  EXPECT_THROW(DataLoader(ds, o), kg::Error);
}

TEST_F(DataLoaderTest, RealSyntheticRatio) {
  auto ds = tiny_dataset(*root_, false);
  LoaderOptions o;
  o.epoch_size = 400;
  for (double ratio : {0.0, 0.2, 1.0}) {
    o.real_ratio = ratio;
    DataLoader dl(ds, o);
    int real = 0;
    for (size_t i : dl.epoch_order(0)) real += !ds->frame(i).synthetic();
    EXPECT_NEAR(real / 400.0, ratio, 0.07) << ratio;
  }
}

TEST_F(DataLoaderTest, RejectsImpossibleOptionsAndMismatchedBatches) {
  const auto root = testing::make_tiny_root("loader_opts", 2, 0);
  auto ds = tiny_dataset(root, false);
  LoaderOptions o;
  o.real_ratio = 0.2;  // needs synthetic frames, the list has none
  try {
    DataLoader dl(ds, o);
    ADD_FAILURE() << "no throw";
  } catch (const kg::Error& e) {
    EXPECT_NE(std::string(e.what()).find("no synthetic frame"), std::string::npos) << e.what();
  }
  o = LoaderOptions{};
  o.batch_size = 0;
  EXPECT_THROW(DataLoader(ds, o), kg::Error);
  // collate refuses samples of different shapes, naming the frame.
  std::vector<Sample> two = {ds->get(0), ds->get(1)};
  two[1].points.pop_back();
  try {
    collate(std::move(two));
    ADD_FAILURE() << "no throw";
  } catch (const kg::Error& e) {
    EXPECT_NE(std::string(e.what()).find("data/0001/000002"), std::string::npos) << e.what();
  }
}

TEST_F(DataLoaderTest, BadFramesAreReportedCountedAndSkipped) {
  const auto root = testing::make_tiny_root("loader_bad", 4, 0);
  fs::remove(frame_paths(root, {1, 2}).depth);
  { std::ofstream(frame_paths(root, {1, 3}).meta) << "garbage"; }
  auto ds = tiny_dataset(root, false);
  LoaderOptions o;
  o.batch_size = 2;
  o.report_bad_frames = false;
  DataLoader dl(ds, o);
  const auto e = run_epoch(dl, 0);
  ASSERT_EQ(e.size(), 2u);
  for (const auto& b : e) {
    EXPECT_EQ(b.size, 2);  // bad frames were replaced by good ones
    for (const auto& id : b.ids) EXPECT_TRUE(id.frame == 1 || id.frame == 4) << id.rel();
  }
  EXPECT_GE(dl.bad_frame_count(), 2);
  const auto msgs = dl.bad_frame_messages();
  ASSERT_EQ(msgs.size(), 2u);
  EXPECT_NE(msgs[0].find("missing depth image"), std::string::npos) << msgs[0];
  EXPECT_NE(msgs[1].find("000003-meta.mat"), std::string::npos) << msgs[1];
}

}  // namespace
}  // namespace kg::data
