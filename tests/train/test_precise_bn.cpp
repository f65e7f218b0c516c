// Precise BN: recalibrate_batch_norm re-estimates every running statistic from its batches alone (the
// previous values do not matter), deterministically, without touching parameters or the mode; the trainer
// runs it before each validation and a run interrupted and resumed with it on still equals the uninterrupted
// one.
#include "model/precise_bn.h"

#include <gtest/gtest.h>

#include <string>

#include "core/ops.h"
#include "model/checkpoint.h"
#include "model/net_factory.h"
#include "test_trainer_util.h"
#include "test_util.h"
#include "train/trainer.h"

namespace kg::train {
namespace {

using kg::test::TempDir;
using test::read_metrics;
using test::same_tensors;
using test::tiny_config;

bool is_running_stat(const std::string& name) {
  return name.find("running_mean") != std::string::npos || name.find("running_var") != std::string::npos;
}

TensorMap running_stats(const nn::Module& m) {
  TensorMap out;
  for (const auto& [n, t] : m.named_buffers())
    if (is_running_stat(n)) out[n] = t.contiguous().clone();
  return out;
}

TEST(PreciseBn, ReestimatesEveryRunningStatisticFromItsBatchesAlone) {
  const model::Config cfg = tiny_config();
  Generator gen(7);
  auto net = model::make_net(cfg, gen);
  net->eval();
  const TensorMap before = running_stats(*net);
  ASSERT_GT(before.size(), 20u);
  std::vector<std::pair<std::string, Tensor>> params0;
  for (const auto& [n, p] : net->named_parameters()) params0.emplace_back(n, p.contiguous().clone());

  const model::PreciseBnResult r = model::recalibrate_batch_norm(*net, cfg, cfg.data.train_split, 3, 11);
  EXPECT_EQ(r.batches, 3);
  EXPECT_EQ(r.frames, 3 * cfg.train.batch_size);
  EXPECT_FALSE(net->is_training());  // mode restored
  const TensorMap a = running_stats(*net);
  ASSERT_EQ(a.size(), before.size());
  int changed = 0;
  for (const auto& [n, t] : a) changed += t.to_vector<float>() != before.at(n).to_vector<float>();
  EXPECT_EQ(changed, static_cast<int>(a.size())) << "every running statistic is re-estimated";
  size_t i = 0;
  for (const auto& [n, p] : net->named_parameters()) {
    EXPECT_EQ(p.contiguous().to_vector<float>(), params0[i].second.to_vector<float>()) << n;
    ++i;
  }
  // Scramble the statistics: the first batch has momentum 1, so the result does not depend on them.
  for (const auto& [n, t] : net->named_buffers())
    if (is_running_stat(n)) copy_(t, full(t.shape(), 3.5f));
  net->train();
  model::recalibrate_batch_norm(*net, cfg, cfg.data.train_split, 3, 11);
  EXPECT_TRUE(net->is_training());
  {
    const TensorMap b = running_stats(*net);
    for (const auto& [n, t] : a) EXPECT_EQ(t.to_vector<float>(), b.at(n).to_vector<float>()) << n;
  }
  // Another seed draws other frames.
  model::recalibrate_batch_norm(*net, cfg, cfg.data.train_split, 1, 12);
  EXPECT_FALSE(same_tensors(running_stats(*net), a));
  EXPECT_NE(kg::test::error_message([&] {
              model::recalibrate_batch_norm(*net, cfg, cfg.data.train_split, 0, 1);
            }).find("expected batches >= 1"),
            std::string::npos);
}

TEST(PreciseBn, TrainerRecalibratesBeforeValidationAndResumesExactly) {
  TempDir dir("precise_bn_resume");
  TrainerOptions o;
  int calls = 0;
  TensorMap seen;  // the statistics the last validation saw
  o.validate = [&](nn::kgpose::KGposeNet& net, const model::Config&) {
    ++calls;
    seen = running_stats(net);
    ValidationResult v;
    v.adds_auc = 10.0 * calls;
    return v;
  };
  const std::vector<std::string> base = {"train.epochs=3", "train.checkpoint_every=0",
                                         "train.precise_bn_batches=2", "eval.every_epochs=1"};
  auto with = [&](std::vector<std::string> more) {
    more.insert(more.begin(), base.begin(), base.end());
    return tiny_config(more);
  };
  const TrainResult full = Trainer(with({}), dir.path / "full", o).run();
  ASSERT_EQ(full.step, 6) << full.message;
  EXPECT_EQ(calls, 3);
  const auto pb = read_metrics(dir.path / "full", "precise_bn");
  ASSERT_EQ(pb.size(), 3u);
  EXPECT_EQ(pb[0]["batches"].get<int64_t>(), 2);
  // The last validation saw the statistics that the final checkpoint holds.
  const model::Checkpoint ca = model::load_checkpoint(full.last_checkpoint);
  for (const auto& [n, t] : seen) EXPECT_EQ(t.to_vector<float>(), ca.model.at(n).to_vector<float>()) << n;

  const TrainResult first = Trainer(with({"train.max_steps=3"}), dir.path / "split", o).run();
  ASSERT_EQ(first.step, 3) << first.message;
  TrainerOptions o2 = o;
  o2.resume = first.last_checkpoint;
  const TrainResult second = Trainer(with({}), dir.path / "split", o2).run();
  ASSERT_EQ(second.step, 6) << second.message;
  const auto a = read_metrics(dir.path / "full"), b = read_metrics(dir.path / "split");
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i)
    for (const auto& [k, v] : a[i]["loss"].items())
      EXPECT_EQ(v.get<double>(), b[i]["loss"][k].get<double>()) << "step " << i + 1 << " term " << k;
  const model::Checkpoint cb = model::load_checkpoint(second.last_checkpoint);
  EXPECT_TRUE(same_tensors(ca.model, cb.model));
}

}  // namespace
}  // namespace kg::train
