// Config: defaults, YAML reading, errors that name the key, --set overrides, dump round trip, shipped
// configs.
#include <gtest/gtest.h>

#include <string>

#include "core/check.h"
#include "model/config.h"

#include "test_util.h"

namespace kg::train {
namespace {

// The message of the kg::Error thrown by fn ("" when nothing is thrown).
using kg::test::error_message;

#define EXPECT_ERROR_HAS(expr, text)                                              \
  do {                                                                            \
    const std::string msg_ = error_message([&] { (void)(expr); });                \
    EXPECT_NE(msg_.find(text), std::string::npos) << "message: '" << msg_ << "'"; \
  } while (0)

TEST(Config, DefaultsArePaperSetting) {
  model::Config c;
  EXPECT_EQ(c.train.epochs, 40);
  EXPECT_EQ(c.train.batch_size, 4);
  EXPECT_EQ(c.data.n_points, 12800);
  EXPECT_EQ(c.data.image_height, 480);
  EXPECT_EQ(c.data.image_width, 640);
  EXPECT_EQ(c.train.alpha, 2.0);
  EXPECT_EQ(c.train.mu, 2.0);
  EXPECT_EQ(c.data.symmetric_ids, (std::vector<int64_t>{13, 16, 19, 20, 21}));
  EXPECT_NO_THROW(model::validate_config(c));
}

TEST(Config, SyncBatchNormKey) {
  EXPECT_TRUE(
      model::Config().train.sync_bn);  // data-parallel runs synchronise BatchNorm unless told otherwise
  EXPECT_FALSE(model::parse_config("train:\n  sync_bn: false\n", "x.yaml").train.sync_bn);
  EXPECT_FALSE(model::parse_config("", "x.yaml", {"train.sync_bn=false"}).train.sync_bn);
  EXPECT_ERROR_HAS(model::parse_config("train:\n  sync_bn: 2\n", "x.yaml"),
                   "x.yaml:2: train.sync_bn: expected true or false");
  EXPECT_NE(model::config_to_yaml(model::Config()).find("sync_bn: true"), std::string::npos);
}

TEST(Config, ParsesPartialFileOverDefaults) {
  model::Config c = model::parse_config(
      "train:\n  lr: 0.002\n  cycle_momentum: false\ndata:\n  symmetric_ids: [1, 2]\n"
      "  root: /tmp/ds\n",
      "x.yaml");
  EXPECT_EQ(c.train.lr, 0.002);
  EXPECT_FALSE(c.train.cycle_momentum);
  EXPECT_EQ(c.data.symmetric_ids, (std::vector<int64_t>{1, 2}));
  EXPECT_EQ(c.data.root, "/tmp/ds");
  EXPECT_EQ(c.train.epochs, 40);
  EXPECT_TRUE(model::parse_config("", "empty.yaml") == model::Config{});
}

TEST(Config, TypeErrorsNameFileLineAndKey) {
  EXPECT_ERROR_HAS(model::parse_config("train:\n  lr: abc\n", "x.yaml"),
                   "x.yaml:2: train.lr: expected a number, got 'abc'");
  EXPECT_ERROR_HAS(model::parse_config("train:\n  epochs: 2.5\n", "x.yaml"),
                   "train.epochs: expected an integer, got '2.5'");
  EXPECT_ERROR_HAS(model::parse_config("train:\n  deterministic: maybe\n", "x.yaml"),
                   "train.deterministic: expected true or false, got 'maybe'");
  EXPECT_ERROR_HAS(model::parse_config("data:\n  symmetric_ids: [1, x]\n", "x.yaml"),
                   "data.symmetric_ids[1]: expected an integer, got 'x'");
  EXPECT_ERROR_HAS(model::parse_config("data:\n  symmetric_ids: 5\n", "x.yaml"),
                   "data.symmetric_ids: expected a list of integers, got '5'");
  EXPECT_ERROR_HAS(model::parse_config("data:\n  root: [a]\n", "x.yaml"),
                   "data.root: expected a string, got a list");
  // Not UTF-8 (a lone 0x92, found by fuzzing): written back it would read as U+FFFD, another path.
  EXPECT_ERROR_HAS(model::parse_config("data:\n  root: \"ab\x92" "cd\"\n", "x.yaml"),
                   "data.root: the value is not valid UTF-8");
  EXPECT_ERROR_HAS(model::parse_config("data:\n  root: \"\xc0\xaf\"\n", "x.yaml"),
                   "not valid UTF-8");  // overlong
  EXPECT_NO_THROW(model::parse_config("data:\n  root: \"/data/ycb_vid\xc3\xa9o/\xe2\x82\xac\"\n", "x.yaml"));
  model::Config d;
  EXPECT_ERROR_HAS(model::apply_override(d, "data.root=a\xff"),
                   "--set data.root: the value is not valid UTF-8");
  EXPECT_ERROR_HAS(model::parse_config("train:\n  lr:\n", "x.yaml"),
                   "train.lr: expected a number, got nothing");
  EXPECT_ERROR_HAS(model::parse_config("train: 5\n", "x.yaml"), "train: expected a mapping of keys");
}

TEST(Config, UnknownKeysAreErrorsWithSuggestions) {
  EXPECT_ERROR_HAS(model::parse_config("train:\n  lrr: 0.1\n", "x.yaml"),
                   "x.yaml:2: train.lrr: unknown key (did you mean train.lr?)");
  EXPECT_ERROR_HAS(model::parse_config("train:\n  n_points: 10\n", "x.yaml"),
                   "train.n_points: unknown key (did you mean data.n_points?)");
  const std::string far =
      error_message([] { model::parse_config("train:\n  completely_unrelated: 1\n", "x.yaml"); });
  EXPECT_NE(far.find("train.completely_unrelated: unknown key"), std::string::npos) << far;
  EXPECT_EQ(far.find("did you mean"), std::string::npos) << far;
  EXPECT_ERROR_HAS(model::parse_config("optim:\n  lr: 1\n", "x.yaml"), "optim: unknown section");
  EXPECT_ERROR_HAS(model::parse_config("train:\n  lr: 0.1\n  lr: 0.2\n", "x.yaml"),
                   "train.lr: duplicate key");
  EXPECT_ERROR_HAS(model::parse_config("train: [\n", "bad.yaml"), "bad.yaml:");
}

TEST(Config, SetOverrides) {
  model::Config c = model::parse_config(
      "train:\n  lr: 0.002\n", "x.yaml",
      {"train.lr=0.01", "data.symmetric_ids=[3, 4]", "data.root=/a/b=c", "data.augment=false"});
  EXPECT_EQ(c.train.lr, 0.01);
  EXPECT_EQ(c.data.symmetric_ids, (std::vector<int64_t>{3, 4}));
  EXPECT_EQ(c.data.root, "/a/b=c");  // only the first '=' splits
  EXPECT_FALSE(c.data.augment);
  model::Config d;
  EXPECT_ERROR_HAS(model::apply_override(d, "train.lr=abc"), "--set train.lr: expected a number, got 'abc'");
  EXPECT_ERROR_HAS(model::apply_override(d, "train.lrr=1"),
                   "--set train.lrr: unknown key (did you mean train.lr?)");
  EXPECT_ERROR_HAS(model::apply_override(d, "train.lr"), "expected key=value");
  // Overrides are validated with the rest.
  EXPECT_ERROR_HAS(model::parse_config("", "x.yaml", {"train.batch_size=0"}),
                   "x.yaml: train.batch_size: expected >= 1, got 0");
}

TEST(Config, ValidationNamesKeyAndRange) {
  EXPECT_ERROR_HAS(model::parse_config("train:\n  schedule: step\n", "x.yaml"),
                   "train.schedule: expected one_cycle or constant, got 'step'");
  EXPECT_ERROR_HAS(model::parse_config("data:\n  symmetric_ids: [13, 40]\n", "x.yaml"), "data.symmetric_ids");
  EXPECT_ERROR_HAS(model::parse_config("train:\n  pct_start: 1.5\n", "x.yaml"),
                   "train.pct_start: expected in (0, 1)");
  EXPECT_ERROR_HAS(model::parse_config("train:\n  lr: -1\n", "x.yaml"), "train.lr: expected > 0");
  EXPECT_ERROR_HAS(
      model::parse_config("eval:\n  pose_solver: ransac\n", "x.yaml"),
      "eval.pose_solver: expected regression (the paper's) or keypoints (least-squares fit), got 'ransac'");
  EXPECT_EQ(model::parse_config("eval:\n  pose_solver: keypoints\n", "x.yaml").eval.pose_solver, "keypoints");
}

TEST(Config, DumpRoundTripsEveryKey) {
  model::Config c;
  c.train.lr = 0.1 + 0.2;  // not exactly representable in short decimal form
  c.train.epochs = 7;
  c.data.root = "path with: colon";
  c.data.kind = "synthetic";
  c.data.symmetric_ids = {};
  c.eval.split = "true";  // a string that looks like a bool
  c.train.deterministic = true;
  const std::string y = model::config_to_yaml(c);
  const model::Config back = model::parse_config(y, "dump.yaml");
  EXPECT_TRUE(back == c) << y;
  EXPECT_EQ(back.train.lr, 0.1 + 0.2);
  EXPECT_EQ(back.eval.split, "true");
  for (const std::string& key : model::config_keys())
    EXPECT_NE(y.find(key.substr(key.find('.') + 1) + ":"), std::string::npos)
        << key << " missing in the dump";
}

TEST(Config, ShippedConfigsLoad) {
  const std::string dir = std::string(KG_SOURCE_DIR) + "/configs/";
  const model::Config ycb = model::load_config(dir + "ycb.yaml");
  EXPECT_EQ(ycb.train.epochs, 40);
  EXPECT_EQ(ycb.train.batch_size, 4);
  EXPECT_EQ(ycb.data.n_points, 12800);
  EXPECT_EQ(ycb.data.image_width, 640);
  EXPECT_EQ(ycb.train.schedule, "one_cycle");
  EXPECT_EQ(ycb.train.delta_first, 0.01);
  EXPECT_EQ(ycb.train.delta_second, 1.0);
  const model::Config syn = model::load_config(dir + "synthetic.yaml");
  EXPECT_EQ(syn.data.kind, "synthetic");
  EXPECT_LT(syn.data.n_points, ycb.data.n_points);
  EXPECT_LT(syn.data.image_width, ycb.data.image_width);
  const model::Config tiny = model::load_config(dir + "tiny.yaml");
  EXPECT_LE(tiny.data.n_points, 1024);
  EXPECT_ERROR_HAS(model::load_config(dir + "no_such.yaml"), "no_such.yaml");
}

TEST(Config, DeltaSchedule) {
  model::TrainConfig t;  // 40 epochs, switch at half
  EXPECT_EQ(model::loss_delta(t, 0), 0.01);
  EXPECT_EQ(model::loss_delta(t, 19), 0.01);
  EXPECT_EQ(model::loss_delta(t, 20), 1.0);
  EXPECT_EQ(model::loss_delta(t, 39), 1.0);
  t.epochs = 5;  // 2.5: epochs 0, 1, 2 use delta_first
  EXPECT_EQ(model::loss_delta(t, 2), 0.01);
  EXPECT_EQ(model::loss_delta(t, 3), 1.0);
}

}  // namespace
}  // namespace kg::train
