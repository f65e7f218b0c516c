// Under mpirun: the Trainer (what kgpose_train runs) data-parallel over W ranks on the tiny synthetic dataset
// (tests/tiny_synth_dataset.h, configs/tiny.yaml, global batch W = one frame per rank):
//  - one step equals one step of one process with the same global batch (synchronised BatchNorm, dropout
//    off): the logged loss terms, the averaged gradients and the parameters afterwards, within float
//    tolerance, and every rank holds bit-identical weights and buffers;
//  - a W-rank checkpoint resumed by W ranks continues with the losses and weights of the uninterrupted run;
//  - resuming with another number of processes, or a global batch not divisible by W, fails with an error
//    naming both numbers / the key, on every rank (no rank is left waiting).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "model/checkpoint.h"
#include "model/config.h"
#include "mpi_test_group.h"
#include "nn/batch_norm.h"
#include "test_util.h"
#include "tiny_synth_dataset.h"
#include "train/trainer.h"

namespace kg::train {
namespace {

namespace fs = std::filesystem;
using kg::test::mpi_group;
using kg::test::TempDir;

/// Rank 0's string on every rank.
std::string broadcast_string(std::string s) {
  const Distributed& d = mpi_group();
  int64_t n = static_cast<int64_t>(s.size());
  d.broadcast_bytes(&n, sizeof(n));
  s.resize(static_cast<size_t>(n));
  d.broadcast_bytes(s.data(), n);
  return s;
}

/// A directory made by rank 0 and seen by every rank under the same path (one machine: /tmp is shared).
/// Removed by rank 0 after every rank has left the scope.
class SharedDir {
 public:
  explicit SharedDir(const std::string& tag) {
    if (mpi_group().is_main()) own_ = std::make_unique<TempDir>(tag);
    path = broadcast_string(own_ ? own_->path.string() : std::string());
  }
  ~SharedDir() { mpi_group().barrier(); }
  SharedDir(const SharedDir&) = delete;
  SharedDir& operator=(const SharedDir&) = delete;
  fs::path path;

 private:
  std::unique_ptr<TempDir> own_;
};

/// tests/tiny_synth_dataset.h's dataset (seed 3, 4 training frames), generated once by rank 0. Rank 0's
/// directory goes at exit, after main()'s last collective, when no rank reads it any more.
const fs::path& tiny_dataset() {
  static const fs::path root = [] {
    static std::unique_ptr<TempDir> own;
    std::string path;
    if (mpi_group().is_main()) {
      own = std::make_unique<TempDir>("mpi_trainer_ds");
      kg::test::make_tiny_synth_dataset(own->path / "root", 3);
      path = (own->path / "root").string();
    }
    return fs::path(broadcast_string(path));  // after rank 0 has written it
  }();
  return root;
}

/// configs/tiny.yaml on the tiny dataset with a global batch of W (one frame per rank) and no dropout (the
/// ranks draw their own masks, so a comparison with one process needs it off).
model::Config tiny_config(const std::vector<std::string>& extra) {
  const int W = mpi_group().world_size();
  std::vector<std::string> sets = {"data.root=" + tiny_dataset().string(),
                                   "train.batch_size=" + std::to_string(W), "model.rgb_drop_1=0",
                                   "model.rgb_drop_2=0", "eval.every_epochs=0"};
  sets.insert(sets.end(), extra.begin(), extra.end());
  return model::load_config(fs::path(KG_SOURCE_DIR) / "configs/tiny.yaml", sets);
}

struct RunOutput {
  TrainResult result;
  std::vector<std::map<std::string, double>> losses;  // per step, as logged
  TensorMap state;                                    // the network's state_dict afterwards
  TensorMap grads;                                    // parameter gradients of step 1 (after the all-reduce)
};

/// One Trainer run; `dist` nullptr: this process alone.
// `reducer`: set on every batch norm of the network once it is built (a one-process run with the ranks' ops).
RunOutput train(const model::Config& cfg, const fs::path& run_dir, const Distributed* dist,
                const fs::path& resume = {}, std::shared_ptr<StatReducer> reducer = nullptr) {
  TrainerOptions o;
  o.dist = dist;
  o.resume = resume;
  o.handle_sigint = false;
  if (reducer)
    o.after_build = [reducer](nn::kgpose::KGposeNet& net) { nn::set_batch_norm_stat_reducer(net, reducer); };
  RunOutput r;
  o.after_step = [&](int64_t, const std::map<std::string, double>& l) { r.losses.push_back(l); };
  o.after_backward = [&](const std::vector<NamedParameter>& ps) {
    if (!r.grads.empty()) return;
    for (const auto& [k, p] : ps)
      if (p.grad().defined()) r.grads[k] = p.grad().detach().clone();
  };
  Trainer tr(cfg, run_dir, o);
  r.result = tr.run();
  for (const auto& [k, t] : tr.net()->state_dict()) r.state[k] = t.clone();
  return r;
}

/// max |a - b| / max(max |b|, floor) over one tensor (floating tensors), 0 for equal integer tensors.
double rel_err(const Tensor& a, const Tensor& b, double floor) {
  const auto x = a.to_vector<double>(), y = b.to_vector<double>();
  double d = 0, m = floor;
  for (size_t i = 0; i < x.size(); ++i) {
    d = std::max(d, std::fabs(x[i] - y[i]));
    m = std::max(m, std::fabs(y[i]));
  }
  return d / m;
}

double rel_diff(double a, double b) { return std::fabs(a - b) / std::max(1e-12, std::fabs(b)); }

/// The names of this rank's tensors that differ from rank 0's, bit for bit ("" when none; every rank gets the
/// answer for itself).
std::string differences_from_rank0(const TensorMap& state) {
  std::vector<Tensor> mine, root;
  std::vector<std::string> names;
  for (const auto& [k, t] : state) {
    names.push_back(k);
    mine.push_back(t);
    root.push_back(t.clone());
  }
  mpi_group().broadcast(root);
  std::string out;
  for (size_t i = 0; i < mine.size(); ++i) {
    const Tensor a = mine[i].contiguous(), b = root[i].contiguous();
    const size_t bytes = static_cast<size_t>(a.numel()) * size_of(a.dtype());
    if (bytes && std::memcmp(a.raw_data(), b.raw_data(), bytes) != 0)
      out += (out.empty() ? "" : ", ") + names[i];
  }
  return out;
}

TEST(MpiTrainer, OneStepEqualsOneProcessWithTheGlobalBatch) {
  const Distributed& d = mpi_group();
  SharedDir dir("mpi_trainer_parity");
  const model::Config cfg = tiny_config({"train.max_steps=1"});
  const RunOutput dp = train(cfg, dir.path / "dp", &d);
  EXPECT_EQ(dp.result.status, TrainStatus::stopped) << dp.result.message;
  EXPECT_EQ(dp.result.step, 1);
  EXPECT_EQ(differences_from_rank0(dp.state), "")
      << "rank " << d.rank() << "'s tensors that differ from rank 0's";

  // The reference: rank 0 alone, the same global batch; the others wait. (A lambda, so that an ASSERT on
  // rank 0 returns from it and not from the test, which would skip the barrier the others wait in.)
  if (d.is_main())
    [&] {
      // The one process runs the same ops as the ranks: with a stat reducer installed (a sum over one
      // process), the EdgeConv BatchNorm takes the composite path instead of the fused op. The two differ in
      // float rounding, which the feature-space k-NN and the candidate selection can turn into discrete
      // flips.
      struct OneProcess final : StatReducer {
        void sum(double*, int64_t) override {}
      };
      const RunOutput ref = train(cfg, dir.path / "ref", nullptr, {}, std::make_shared<OneProcess>());
      ASSERT_EQ(ref.losses.size(), 1u);
      ASSERT_EQ(dp.losses.size(), 1u);
      // 1e-4: summation order differs (per-rank partial sums); wrong loss scaling or unsynchronised BatchNorm
      // give errors of 1e-2 to 1. (3 ranks measured 1.5e-5 on rot, the mean over the batch's objects.)
      for (const auto& [k, v] : ref.losses[0])
        EXPECT_LE(rel_diff(dp.losses[0].at(k), v), 1e-4)
            << "term " << k << ": " << d.world_size() << " ranks " << dp.losses[0].at(k) << ", one process "
            << v;
      // Gradients, relative to the largest of the whole network (a tensor whose gradient is float noise, e.g.
      // a bias before BatchNorm, has no meaningful relative error of its own).
      ASSERT_EQ(dp.grads.size(), ref.grads.size());
      double gmax = 0;
      for (const auto& [k, g] : ref.grads)
        for (double v : g.to_vector<double>()) gmax = std::max(gmax, std::fabs(v));
      double gworst = 0;
      std::string gwhere;
      for (const auto& [k, g] : ref.grads) {
        const double e = rel_err(dp.grads.at(k), g, gmax);
        if (e > gworst) gworst = e, gwhere = k;
      }
      // float32 through a deep network whose BatchNorm sums are taken in another order, and whose discrete
      // choices (feature-space k-NN, max over edges, the pose candidate nearest to the mean) can flip on such
      // differences: seen 4e-4 (2 ranks) and 8e-3 (3 ranks) of the largest. A wrong loss scaling or an
      // unsynchronised BatchNorm gives errors of the order of the gradients (with the EdgeConv BatchNorm left
      // local the loss alone differed by 3-5 %).
      EXPECT_LE(gworst, 2e-2) << "gradients differ most at " << gwhere;
      // Parameters after the AdamW step. Its first update is lr * g / (|g| + eps) ~ lr * sign(g): where the
      // two gradients differ by more than a tenth of the gradient itself (float noise on a near-zero
      // gradient), the weights may differ by up to 2 lr; elsewhere by at most what a tenth of |g| can change
      // in lr * g / (|g| + eps), 0.1 lr (at |g| near eps; far less for larger gradients).
      const double lr0 = [&] {  // the lr of step 1 as logged (one-cycle's first)
        std::ifstream in(dir.path / "ref" / "metrics.jsonl");
        std::string line;
        std::getline(in, line);
        return nlohmann::json::parse(line).at("lr").get<double>();
      }();
      double pworst = 0;
      std::string pwhere;
      int64_t noise = 0, total = 0;
      for (const auto& [k, g] : ref.grads) {
        const auto gr = g.to_vector<double>(), gd = dp.grads.at(k).to_vector<double>(),
                   a = dp.state.at(k).to_vector<double>(), b = ref.state.at(k).to_vector<double>();
        for (size_t i = 0; i < a.size(); ++i, ++total) {
          const double diff = std::fabs(a[i] - b[i]) / lr0;
          if (std::fabs(gr[i]) < 10 * std::fabs(gd[i] - gr[i])) {
            ++noise;
            EXPECT_LE(diff, 2.0 + 1e-3) << k << "[" << i << "]: weights " << a[i] << " vs " << b[i]
                                        << ", gradients " << gd[i] << " vs " << gr[i];
          } else if (diff > pworst) {
            pworst = diff, pwhere = k;
          }
        }
      }
      EXPECT_LE(pworst, 0.1) << "parameters differ most at " << pwhere << " (in units of the lr)";
      for (const auto& [k, t] : ref.state) {
        if (!is_floating(t.dtype())) {
          EXPECT_EQ(t.to_vector<double>(), dp.state.at(k).to_vector<double>()) << k;
        }
      }
      // Buffers (BatchNorm running statistics, synchronised): as one process.
      double bworst = 0;
      std::string bwhere;
      for (const auto& [k, t] : ref.state)
        if (is_floating(t.dtype()) && !ref.grads.count(k)) {
          const double e = rel_err(dp.state.at(k), t, 1e-6);
          if (e > bworst) bworst = e, bwhere = k;
        }
      EXPECT_LE(bworst, 1e-4) << "buffers differ most at " << bwhere;
      std::printf(
          "  %d ranks vs one process, one step: total loss %.9g vs %.9g; max gradient error %.2g of the "
          "largest (%s); max weight difference %.2g lr (%s); %lld of %lld weights with noise-level "
          "gradients; buffers %.2g\n",
          d.world_size(), dp.losses[0].at("total"), ref.losses[0].at("total"), gworst, gwhere.c_str(), pworst,
          pwhere.c_str(), static_cast<long long>(noise), static_cast<long long>(total), bworst);
    }();
  d.idle_barrier();
}

TEST(MpiTrainer, CheckpointOfARankGroupResumesUnderTheSameWorldSize) {
  const Distributed& d = mpi_group();
  SharedDir dir("mpi_trainer_resume");
  // 2 epochs of 4 / W steps; with 2 ranks the split after step 1 falls inside the first epoch.
  const RunOutput full =
      train(tiny_config({"train.max_steps=2", "train.checkpoint_every=0"}), dir.path / "full", &d);
  ASSERT_EQ(full.result.step, 2) << full.result.message;
  const RunOutput first =
      train(tiny_config({"train.max_steps=1", "train.checkpoint_every=0"}), dir.path / "split", &d);
  ASSERT_EQ(first.result.status, TrainStatus::stopped) << first.result.message;
  // Only rank 0 writes; every rank reads the same directory.
  const fs::path ck = broadcast_string(first.result.last_checkpoint.string());
  EXPECT_EQ(d.is_main(), !first.result.last_checkpoint.empty());
  ASSERT_TRUE(fs::exists(ck / "state.json")) << ck;
  EXPECT_EQ(model::load_checkpoint(ck).state.extra.at("world_size").get<int64_t>(), d.world_size());
  const RunOutput second =
      train(tiny_config({"train.max_steps=2", "train.checkpoint_every=0"}), dir.path / "split", &d, ck);
  ASSERT_EQ(second.result.step, 2) << second.result.message;
  ASSERT_EQ(second.losses.size(), 1u);
  for (const auto& [k, v] : full.losses[1])
    EXPECT_LE(rel_diff(second.losses[0].at(k), v), 1e-6) << "step 2 term " << k;
  double worst = 0;
  for (const auto& [k, t] : full.state)
    if (is_floating(t.dtype())) worst = std::max(worst, rel_err(second.state.at(k), t, 1e-3));
  EXPECT_LE(worst, 1e-6);
  if (d.is_main()) {
    // metrics.jsonl: step 1 of the first part, then step 2 of the resumed one.
    std::ifstream in(dir.path / "split" / "metrics.jsonl");
    std::vector<int64_t> steps;
    for (std::string line; std::getline(in, line);)
      if (!line.empty()) steps.push_back(nlohmann::json::parse(line).at("step").get<int64_t>());
    EXPECT_EQ(steps, (std::vector<int64_t>{1, 2}));
    std::printf("  resumed at step 1 under %d ranks: step-2 total loss %.9g (uninterrupted %.9g)\n",
                d.world_size(), second.losses[0].at("total"), full.losses[1].at("total"));
  }
}

TEST(MpiTrainer, ResumingWithAnotherWorldSizeFailsOnEveryRank) {
  const Distributed& d = mpi_group();
  const int W = d.world_size();
  SharedDir dir("mpi_trainer_world");
  const model::Config cfg = tiny_config({"train.max_steps=1"});
  // A W-rank checkpoint, resumed by one process (rank 0 alone; the others wait).
  const RunOutput group_run = train(cfg, dir.path / "group", &d);
  const fs::path group_ck = broadcast_string(group_run.result.last_checkpoint.string());
  if (d.is_main()) {
    const std::string msg = kg::test::error_message(
        [&] { train(tiny_config({"train.max_steps=2"}), dir.path / "group", nullptr, group_ck); });
    EXPECT_NE(msg.find("written by " + std::to_string(W) + " process(es)"), std::string::npos) << msg;
    EXPECT_NE(msg.find("this run has 1"), std::string::npos) << msg;
    EXPECT_NE(msg.find(group_ck.string()), std::string::npos) << msg;
  }
  d.idle_barrier();
  // A one-process checkpoint (rank 0 writes it), resumed by all W ranks: every rank throws, none hangs.
  if (d.is_main()) train(cfg, dir.path / "single", nullptr);
  d.barrier();
  const fs::path single_ck = dir.path / "single" / "checkpoints" / "step-000000001";
  const std::string msg = kg::test::error_message(
      [&] { train(tiny_config({"train.max_steps=2"}), dir.path / "single", &d, single_ck); });
  EXPECT_NE(msg.find("written by 1 process(es)"), std::string::npos) << msg;
  EXPECT_NE(msg.find("this run has " + std::to_string(W)), std::string::npos) << msg;
  EXPECT_TRUE(d.any(msg.empty()) == false);  // every rank got the error
}

TEST(MpiTrainer, GlobalBatchMustBeDivisibleByTheWorldSize) {
  const Distributed& d = mpi_group();
  const int W = d.world_size();
  TrainerOptions o;
  o.dist = &d;
  const std::string msg = kg::test::error_message(
      [&] { Trainer(tiny_config({"train.batch_size=" + std::to_string(W + 1)}), "/nonexistent/run", o); });
  EXPECT_NE(msg.find("train.batch_size = " + std::to_string(W + 1)), std::string::npos) << msg;
  EXPECT_NE(msg.find("divisible by " + std::to_string(W)), std::string::npos) << msg;
}

}  // namespace
}  // namespace kg::train
