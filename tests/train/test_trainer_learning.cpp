// The learning test: configs/overfit.yaml (the tiny network) trained on the 4 training frames of the tiny
// synthetic dataset must halve its loss and score clearly better (ADD-S AUC on those frames, scored with
// eval::evaluate_model as kgpose_train's validation does) than the same network before training.
#include <gtest/gtest.h>

#include "eval/model_predict.h"
#include "model/net_factory.h"
#include "test_trainer_util.h"
#include "train/trainer.h"

namespace kg::train {
namespace {

TEST(TrainerLearning, TinyNetworkOverfitsAFewFrames) {
  kg::test::TempDir dir("trainer_learn");
  const model::Config cfg = test::tiny_config({"train.log_every=1"}, "configs/overfit.yaml");
  eval::ModelPredictOptions po;
  po.max_frames = cfg.eval.max_frames;

  // The untrained network: the trainer's own initialisation (same seed and stream), checked below.
  const model::LoadedModel untrained = model::untrained_model(cfg);
  const eval::EvalSummary before = eval::evaluate_model(*untrained.net, cfg, cfg.eval.split, po);

  TrainerOptions o;
  TensorMap at_step_1;
  o.before_step = [&](int64_t step, nn::kgpose::KGposeNet& net) {
    if (step != 1) return;
    for (const auto& [k, t] : net.state_dict())
      at_step_1[k] = t.clone();  // the state_dict aliases the weights
  };
  o.validate = [&](nn::kgpose::KGposeNet& net, const model::Config& c) {
    const eval::EvalSummary s = eval::evaluate_model(net, c, c.eval.split, po);
    ValidationResult v;
    v.adds_auc = s.all.adds_auc;
    v.addsym_auc = s.all.addsym_auc;
    v.instances = s.instances;
    return v;
  };
  const TrainResult r = Trainer(cfg, dir.path / "run", o).run();
  ASSERT_EQ(r.status, TrainStatus::completed) << r.message;
  ASSERT_TRUE(r.last_validation.has_value());
  EXPECT_TRUE(test::same_tensors(at_step_1, untrained.net->state_dict()))
      << "untrained_model must be the network the trainer starts from";

  const auto recs = test::read_metrics(dir.path / "run");
  ASSERT_EQ(static_cast<int64_t>(recs.size()), r.step);
  const nlohmann::json& first = recs.front()["loss"];
  const nlohmann::json& last = recs.back()["loss"];
  std::cout << "[ learning ] " << r.step << " steps: total " << first["total"] << " -> " << last["total"]
            << ", seg " << first["seg"] << " -> " << last["seg"] << "; ADD-S AUC untrained "
            << before.all.adds_auc << ", trained " << r.last_validation->adds_auc << " (ADD(S) "
            << before.all.addsym_auc << " -> " << r.last_validation->addsym_auc << ", "
            << r.last_validation->instances << " instances)\n";
  // The total of the last step includes delta_second = 1 on the pose terms (0.01 at step 1), so halving it is
  // the stricter check; each of the always-weighted terms falls too.
  EXPECT_LE(last["total"].get<double>(), 0.5 * first["total"].get<double>());
  for (const char* k : {"seg", "kp", "geom"})
    EXPECT_LE(last[k].get<double>(), 0.5 * first[k].get<double>()) << k;
  EXPECT_GE(r.last_validation->adds_auc, before.all.adds_auc + 20.0);
  EXPECT_GE(r.last_validation->adds_auc, 40.0);
}

}  // namespace
}  // namespace kg::train
