// Issue 28 ("Harder guarantees"), the SIGKILL fault test: kgpose_train killed with SIGKILL at random moments
// (at least 20 kills, many of them inside checkpoint writes, some before the first checkpoint exists) and
// restarted each time (--resume auto once a checkpoint exists) must end with the same final checkpoint as an
// uninterrupted run in deterministic mode: model weights, optimiser state and training state bit for bit, and
// the same `best`.
//
// The kill moments come from a seeded RNG, scaled by the timings of the reference run on this machine: a
// short delay (start-up, the resume, the first step and checkpoint write), a delay spread over the next few
// steps, or "at the next checkpoint write" (the checkpoints folder is polled for the process's
// <dir>.tmp-<pid>-<n> folder, and the kill follows within the write's duration). The first attempt in a run
// directory is killed inside the very first checkpoint write, the second (or third, after a kill in the
// start-up) inside the first write of checkpoints/best (end of epoch 0). A kill that lands after the final
// checkpoint is complete does not count toward the 20; when a run finishes before enough kills, another run
// directory follows. Once enough kills landed, the run is let finish. Any other end of an attempt (an exit
// code, another signal) fails the test.
//
// A second test is the regression test of the fault the first one found (a kill inside mark_best()).
#include <gtest/gtest.h>

#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <optional>
#include <random>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "model/checkpoint.h"
#include "test_trainer_util.h"

extern char** environ;

namespace kg::train {
namespace {

namespace fs = std::filesystem;
using kg::test::TempDir;
using test::same_tensors;
using test::tiny_dataset;

constexpr int64_t kEpochs = 10;  // 2 steps an epoch: 20 steps, a few seconds
constexpr int64_t kTotalSteps = 2 * kEpochs;
constexpr int kKills = 24;          // counted kills wanted (>= 20)
constexpr int kMaxRounds = 6;       // run directories at most
constexpr double kWindowSteps = 3;  // random delays spread over the attempt's start-up and this many steps
constexpr double kAttemptTimeout = 180;  // seconds; a hung kgpose_train fails the test

double now() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

std::string read_all(const fs::path& p) {
  std::ifstream in(p);
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// kgpose_train's command line for run directory `run` (a fresh run, or --resume auto).
std::vector<std::string> train_args(const fs::path& run, bool resume) {
  std::vector<std::string> a = {std::string(KG_BIN_DIR) + "/kgpose_train",
                                "--config",
                                std::string(KG_SOURCE_DIR) + "/configs/tiny.yaml",
                                "--set",
                                "data.root=" + tiny_dataset().string(),
                                "--set",
                                "train.epochs=" + std::to_string(kEpochs),
                                "--set",
                                "train.deterministic=true",
                                "--set",
                                "train.checkpoint_every=1",
                                "--run-dir",
                                run.string(),
                                "--quiet"};
  if (resume) {
    a.push_back("--resume");
    a.push_back("auto");
  }
  return a;
}

// Starts argv with stdout and stderr into `log`, stdin from /dev/null; -1 on failure.
pid_t spawn(const std::vector<std::string>& args, const fs::path& log) {
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_addopen(&fa, 0, "/dev/null", O_RDONLY, 0);
  posix_spawn_file_actions_addopen(&fa, 1, log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  posix_spawn_file_actions_adddup2(&fa, 1, 2);
  std::vector<char*> argv;
  for (const std::string& s : args) argv.push_back(const_cast<char*>(s.c_str()));
  argv.push_back(nullptr);
  pid_t pid = -1;
  const int rc = ::posix_spawn(&pid, argv[0], &fa, nullptr, argv.data(), environ);
  posix_spawn_file_actions_destroy(&fa);
  return rc == 0 ? pid : -1;
}

// Whether <run>/checkpoints holds a temporary or moved-aside folder of process `pid` whose name starts with
// `prefix` ("" any: a step checkpoint or `best` write in progress, or left behind by the killed process).
bool has_write_of(const fs::path& ckdir, pid_t pid, const std::string& prefix = "") {
  std::error_code ec;
  const std::string tmp = ".tmp-" + std::to_string(pid) + "-", old = ".old-" + std::to_string(pid) + "-";
  for (fs::directory_iterator it(ckdir, ec), end; !ec && it != end; it.increment(ec)) {
    const std::string n = it->path().filename().string();
    if (n.rfind(prefix, 0) == 0 && (n.find(tmp) != std::string::npos || n.find(old) != std::string::npos))
      return true;
  }
  return false;
}

struct KillPlan {
  enum Kind { none, after_delay, at_checkpoint_write, at_best_write } kind = none;
  double delay = 0;   // seconds after the start (at_checkpoint_write: before looking for a write)
  double within = 0;  // at_checkpoint_write: seconds after the write is first seen
  std::string describe() const {
    char buf[112];
    if (kind == after_delay)
      std::snprintf(buf, sizeof buf, "kill after %.3f s", delay);
    else if (kind == at_checkpoint_write)
      std::snprintf(buf, sizeof buf, "kill %.3f s into the first checkpoint write after %.3f s", within,
                    delay);
    else if (kind == at_best_write)
      std::snprintf(buf, sizeof buf, "kill inside the first write of checkpoints/best");
    else
      std::snprintf(buf, sizeof buf, "no kill");
    return buf;
  }
};

struct Attempt {
  pid_t pid = -1;
  bool killed = false;   // by the plan's SIGKILL
  int exit_code = -1;    // when it exited by itself
  int other_signal = 0;  // when another signal ended it
  double seconds = 0;
  bool timed_out = false;
  double first_write = -1;       // when a checkpoint write of this process was first seen (-1: never)
  double first_checkpoint = -1;  // plan none: when step-000000001 was complete
};

Attempt run_attempt(const std::vector<std::string>& args, const fs::path& run, const fs::path& log,
                    const KillPlan& plan) {
  Attempt a;
  const fs::path ckdir = run / "checkpoints";
  const double t0 = now();
  const pid_t pid = spawn(args, log);
  a.pid = pid;
  if (pid < 0) {
    ADD_FAILURE() << "cannot start " << args[0];
    return a;
  }
  double write_seen = -1;
  bool best_missed =
      false;  // at_best_write: best/ was written between two polls; take the next write instead
  int status = 0;
  for (;;) {
    const pid_t r = ::waitpid(pid, &status, WNOHANG);
    if (r == pid) break;
    const double t = now() - t0;
    if (a.first_write < 0 && has_write_of(ckdir, pid)) a.first_write = t;
    bool fire = false;
    switch (plan.kind) {
      case KillPlan::after_delay: fire = t >= plan.delay; break;
      case KillPlan::at_best_write:
        if (!best_missed && has_write_of(ckdir, pid, "best.")) {
          fire = true;
          break;
        }
        if (!best_missed && fs::exists(ckdir / "best" / "state.json")) best_missed = true;
        if (best_missed && has_write_of(ckdir, pid)) fire = true;
        break;
      case KillPlan::at_checkpoint_write:
        if (t >= plan.delay && write_seen < 0 && a.first_write >= 0 && has_write_of(ckdir, pid))
          write_seen = t;
        fire = write_seen >= 0 && t >= write_seen + plan.within;
        break;
      case KillPlan::none:
        if (a.first_checkpoint < 0 && fs::exists(ckdir / "step-000000001" / "state.json"))
          a.first_checkpoint = t;
        break;
    }
    if (t > kAttemptTimeout) {
      a.timed_out = true;
      fire = true;
    }
    if (fire) {
      ::kill(pid, SIGKILL);
      ::waitpid(pid, &status, 0);
      break;
    }
    std::this_thread::sleep_for(std::chrono::microseconds(200));
  }
  a.seconds = now() - t0;
  if (WIFEXITED(status)) {
    a.exit_code = WEXITSTATUS(status);
  } else if (WIFSIGNALED(status)) {
    if (WTERMSIG(status) == SIGKILL && !a.timed_out && plan.kind != KillPlan::none)
      a.killed = true;
    else
      a.other_signal = WTERMSIG(status);
  }
  return a;
}

// The step of a step-NNNNNNNNN folder.
int64_t step_of(const fs::path& dir) { return std::stoll(dir.filename().string().substr(5)); }

std::string listing(const fs::path& run) {
  std::vector<std::string> names;
  std::error_code ec;
  for (fs::directory_iterator it(run / "checkpoints", ec), end; !ec && it != end; it.increment(ec))
    names.push_back(it->path().filename().string());
  std::sort(names.begin(), names.end());
  std::string s;
  for (const std::string& n : names) s += " " + n;
  return s.empty() ? " (none)" : s;
}

// Two checkpoints: the same model and optimiser tensors (bitwise), optimiser metadata and training state.
void expect_same_checkpoint(const fs::path& got_dir, const fs::path& want_dir, const std::string& what) {
  SCOPED_TRACE(what + ": " + got_dir.string() + " vs the reference " + want_dir.string());
  model::Checkpoint got, want;
  try {
    got = model::load_checkpoint(got_dir);
    want = model::load_checkpoint(want_dir);
  } catch (const Error& e) {
    ADD_FAILURE() << e.what();
    return;
  }
  EXPECT_TRUE(same_tensors(got.model, want.model)) << "model weights";
  EXPECT_TRUE(same_tensors(got.optimizer, want.optimizer)) << "optimizer state";
  EXPECT_EQ(got.optimizer_meta, want.optimizer_meta);
  EXPECT_EQ(got.state.step, want.state.step);
  EXPECT_EQ(got.state.epoch, want.state.epoch);
  EXPECT_EQ(got.state.scheduler, want.state.scheduler);
  EXPECT_EQ(got.state.rngs, want.state.rngs);
  EXPECT_EQ(got.state.extra, want.state.extra);
  EXPECT_EQ(got.state.config_yaml, want.state.config_yaml);
}

TEST(SigkillResume, RandomKillsAndResumeAutoEndWithTheUninterruptedWeights) {
  TempDir dir("sigkill");
  const double t_test = now();

  // The uninterrupted reference, timed: start-up to the first checkpoint, then the steps.
  const fs::path ref = dir.path / "reference";
  const Attempt r0 = run_attempt(train_args(ref, false), ref, dir.path / "reference.log", {});
  ASSERT_EQ(r0.exit_code, 0) << read_all(dir.path / "reference.log");
  char final_name[32];
  std::snprintf(final_name, sizeof final_name, "step-%09lld", static_cast<long long>(kTotalSteps));
  const fs::path ref_final = ref / "checkpoints" / final_name;
  ASSERT_EQ(model::find_latest_checkpoint(ref), ref_final) << listing(ref);
  const bool ref_best = fs::exists(ref / "checkpoints" / "best" / "state.json");
  const double first_ck = r0.first_checkpoint > 0 ? r0.first_checkpoint : 0.3 * r0.seconds;
  const double first_write =
      r0.first_write > 0 && r0.first_write < first_ck ? r0.first_write : 0.9 * first_ck;
  const double write_s = first_ck - first_write;
  const double step_s = std::max(1e-3, (r0.seconds - first_ck) / (kTotalSteps - 1));
  std::printf(
      "[ sigkill ] reference: %lld steps in %.2f s (first checkpoint write seen at %.3f s, complete at "
      "%.3f s; then %.3f s a step)\n",
      static_cast<long long>(kTotalSteps), r0.seconds, first_write, first_ck, step_s);

  std::mt19937_64 rng(20260528);
  std::uniform_real_distribution<double> u01(0, 1);
  int counted = 0, after_finish = 0, before_first = 0, in_first_write = 0, in_write = 0, in_best_write = 0,
      attempts = 0, fresh_restarts = 0, resumes = 0, damaged_reported = 0, damaged_after_kill = 0, rounds = 0;
  std::string kill_steps;  // the newest complete checkpoint's step after each counted kill
  // Seconds from the start of a resumed attempt to its first checkpoint write (loading the checkpoint and
  // skipping the epoch's consumed batches make it longer than a fresh start's): the last one seen, or more
  // when a later attempt was killed before writing.
  double resume_first_write = first_write;
  for (int round = 0; round < kMaxRounds && counted < kKills; ++round) {
    ++rounds;
    SCOPED_TRACE("run directory " + std::to_string(round));
    const fs::path run = dir.path / ("run" + std::to_string(round));
    int64_t latest_step = -1;  // the newest complete checkpoint's step (-1: none)
    bool finished = false, best_planned = false;
    for (int k = 0; !finished; ++k) {
      const bool resume = latest_step >= 0;
      // The kill plan of this attempt (none once enough kills landed: the run then finishes).
      KillPlan plan;
      // Random delays cover the start-up, or the next kWindowSteps steps after it (beyond the end near the
      // end of the run: such an attempt finishes, and the next run directory starts).
      const double startup = (resume ? resume_first_write : first_write) + write_s;
      if (counted < kKills) {
        const double p = u01(rng);
        if (k == 0) {  // inside the very first checkpoint write
          plan.kind = KillPlan::at_checkpoint_write;
          plan.within = u01(rng) * 0.5 * write_s;
        } else if (k == 1 && latest_step < 0 && p < 0.5) {  // a fresh start-up again, before any write
          plan.kind = KillPlan::after_delay;
          plan.delay = u01(rng) * first_write;
        } else if (!best_planned && latest_step < 2) {  // inside the first write of best/ (end of epoch 0)
          plan.kind = KillPlan::at_best_write;
          best_planned = true;
        } else if (p < 0.2) {  // start-up, the resume, the first step and checkpoint write
          plan.kind = KillPlan::after_delay;
          plan.delay = u01(rng) * startup * 1.2;
        } else if (p < 0.55) {  // the next checkpoint write after the next few steps
          plan.kind = KillPlan::at_checkpoint_write;
          plan.delay = 0.8 * startup + u01(rng) * kWindowSteps * step_s;
          plan.within = u01(rng) < 0.2 ? 0 : u01(rng) * write_s;
        } else {  // anywhere in the next few steps
          plan.kind = KillPlan::after_delay;
          plan.delay = 0.9 * startup + u01(rng) * (0.1 * startup + kWindowSteps * step_s);
        }
      }
      const fs::path log = dir.path / ("run" + std::to_string(round) + "-" + std::to_string(k) + ".log");
      const Attempt a = run_attempt(train_args(run, resume), run, log, plan);
      ++attempts;
      if (resume && a.first_write > 0)
        resume_first_write = a.first_write;
      else if (resume && a.killed)
        resume_first_write = std::max(resume_first_write, a.seconds);  // not yet there
      if (k > 0) ++(resume ? resumes : fresh_restarts);
      const std::string out = read_all(log);
      for (size_t at = out.find("skipped damaged checkpoint"); at != std::string::npos;
           at = out.find("skipped damaged checkpoint", at + 1))
        ++damaged_reported;
      std::vector<model::SkippedCheckpoint> skipped;
      std::optional<fs::path> latest;
      try {
        latest = model::find_latest_checkpoint(run, &skipped);
      } catch (const std::exception& e) {
        ADD_FAILURE() << "find_latest_checkpoint after attempt " << k << ": " << e.what();
      }
      const int64_t step_now = latest ? step_of(*latest) : -1;
      std::string note;
      if (a.killed) {
        // Leftovers named with the killed process's pid: it died inside a checkpoint (or best/) write.
        const bool wrote = has_write_of(run / "checkpoints", a.pid);
        const bool wrote_best = has_write_of(run / "checkpoints", a.pid, "best.");
        if (step_now >= kTotalSteps) {
          ++after_finish;
          note = "after the run finished (not counted)";
        } else {
          ++counted;
          kill_steps += " " + std::to_string(step_now);
          in_write += wrote;
          in_best_write += wrote_best;
          if (!latest) {
            ++before_first;
            in_first_write += wrote;
          }
          note = wrote_best ? "inside the write of best/" : wrote ? "inside a checkpoint write" : "";
          if (!latest) note += note.empty() ? "before the first checkpoint" : ", before the first checkpoint";
        }
      }
      damaged_after_kill += static_cast<int>(skipped.size());
      std::printf(
          "[ sigkill ] run %d attempt %2d (%s): %s: %s after %.3f s, newest checkpoint step %lld%s%s\n",
          round, k, resume ? "--resume auto" : "fresh", plan.describe().c_str(),
          a.killed ? "killed" : "exited", a.seconds, static_cast<long long>(step_now),
          note.empty() ? "" : "; ", note.c_str());
      for (const model::SkippedCheckpoint& s : skipped)
        std::printf("[ sigkill ]   damaged: %s: %s\n", s.dir.string().c_str(), s.reason.c_str());
      std::fflush(stdout);
      const std::string context =
          "attempt " + std::to_string(k) + (resume ? " (--resume auto)" : " (fresh)") + " of run directory " +
          std::to_string(round) + ", " + plan.describe() + "; newest complete checkpoint step " +
          std::to_string(step_now) + "; checkpoints:" + listing(run) + "\noutput of the attempt:\n" + out;
      ASSERT_FALSE(a.timed_out) << "ran for more than " << kAttemptTimeout << " s (killed): " << context;
      if (!a.killed) {
        ASSERT_EQ(a.other_signal, 0) << "died of signal " << a.other_signal << ": " << context;
        ASSERT_EQ(a.exit_code, 0) << "exited with code " << a.exit_code << ": " << context;
        finished = true;
      }
      // A kill never loses a complete checkpoint.
      EXPECT_GE(step_now, latest_step)
          << "the newest complete checkpoint went back from step " << latest_step << ": " << context;
      latest_step = step_now;
    }
    // The finished run: the reference's final checkpoint and best/, bit for bit.
    const auto final_ck = model::find_latest_checkpoint(run);
    ASSERT_TRUE(final_ck.has_value()) << listing(run);
    EXPECT_EQ(final_ck->filename(), ref_final.filename()) << listing(run);
    expect_same_checkpoint(*final_ck, ref_final,
                           "final checkpoint of run directory " + std::to_string(round));
    if (ref_best) {
      EXPECT_TRUE(fs::exists(run / "checkpoints" / "best" / "state.json"))
          << "run directory " << round
          << ": the reference has checkpoints/best, the killed and resumed run has "
          << "not; checkpoints:" << listing(run);
      if (fs::exists(run / "checkpoints" / "best" / "state.json"))
        expect_same_checkpoint(run / "checkpoints" / "best", ref / "checkpoints" / "best",
                               "best checkpoint of run directory " + std::to_string(round));
    }
    // metrics.jsonl: the reference's training records, each step once (a resume rewrites what followed its
    // checkpoint; a new run after a kill before the first checkpoint starts the file afresh).
    {
      const auto got = test::read_metrics(run), want = test::read_metrics(ref);
      std::string steps;
      for (const auto& r : got) steps += " " + std::to_string(r["step"].get<int64_t>());
      ASSERT_EQ(got.size(), want.size())
          << "run directory " << round << ": training records of steps" << steps;
      for (size_t i = 0; i < got.size(); ++i) {
        EXPECT_EQ(got[i]["step"], want[i]["step"]) << "record " << i << "; steps" << steps;
        EXPECT_EQ(got[i]["loss"], want[i]["loss"]) << "record " << i;
      }
    }
    for (const auto& e : fs::directory_iterator(run / "checkpoints"))
      if (e.path().filename().string().find(".damaged") != std::string::npos)
        std::printf("[ sigkill ] run %d: set aside as damaged: %s\n", round,
                    e.path().filename().string().c_str());
    // Reported, not checked: what else the kills left in the run directory (temporary files of atomic
    // writes).
    std::string other;
    for (const auto& e : fs::directory_iterator(run)) {
      const std::string n = e.path().filename().string();
      if (n != "checkpoints" && n != "config.yaml" && n != "metrics.jsonl" && n != "tb" &&
          n != ".kgpose_train.lock")
        other += " " + n;
    }
    if (!other.empty())
      std::printf("[ sigkill ] run %d: other files in the run directory:%s\n", round, other.c_str());
  }
  std::printf(
      "[ sigkill ] %d kills counted in %d run directories, %d attempts (%d fresh restarts, %d resumes); "
      "%d before the first checkpoint (%d inside the first checkpoint write); %d inside a checkpoint "
      "write in all (%d inside best/'s); %d after the run finished (not counted); damaged checkpoints: %d "
      "found after a kill, %d reported by a restart; %.1f s\n",
      counted, rounds, attempts, fresh_restarts, resumes, before_first, in_first_write, in_write,
      in_best_write, after_finish, damaged_after_kill, damaged_reported, now() - t_test);
  std::printf("[ sigkill ] newest checkpoint step after each counted kill:%s\n", kill_steps.c_str());
  EXPECT_GE(counted, 20) << "too few kills landed before the runs finished";
  EXPECT_GT(before_first, 0);
  EXPECT_GT(in_write, 0);
}

// The fault the test above found, in isolation: a process killed inside CheckpointManager::mark_best() (after
// the epoch checkpoint that recorded a new best_step) left checkpoints/best missing or at the previous best,
// and the resumed run never wrote it again. The next CheckpointManager completes it from the recorded step.
model::Checkpoint small_checkpoint(int64_t step, int64_t best_step, float value) {
  model::Checkpoint ck;
  ck.model = {{"w", full({2, 2}, value)}};
  ck.state.step = step;
  ck.state.epoch = step / 2;
  ck.state.extra = {{"best_step", best_step}, {"best_adds_auc", 1.0}};
  return ck;
}

float weight_of(const fs::path& ck) { return model::load_checkpoint(ck).model.at("w").to_vector<float>()[0]; }

TEST(SigkillResume, ABestWriteCutShortByAKillIsCompletedByTheNextManager) {
  TempDir dir("sigkill_best");
  const fs::path run = dir.path / "run";
  const fs::path best = run / "checkpoints" / "best";
  auto reopen = [&] { model::CheckpointManager again(run, 2); };  // what a restarted trainer does first
  auto inode = [](const fs::path& p) {
    struct stat st {};
    return ::stat(p.c_str(), &st) == 0 ? st.st_ino : ino_t(0);
  };
  {
    model::CheckpointManager mgr(run, 2);
    mgr.mark_best(mgr.save(small_checkpoint(2, 2, 1)));
    mgr.save(small_checkpoint(3, 2, 2));
    mgr.save(small_checkpoint(4, 4, 3));  // a new best; killed before mark_best: best/ still holds step 2
  }
  ASSERT_EQ(model::load_checkpoint(best).state.step, 2);
  reopen();
  EXPECT_EQ(model::load_checkpoint(best).state.step, 4);
  EXPECT_EQ(weight_of(best), 3);
  // Killed after moving best/ aside, before renaming the new one in: no best/ at all.
  fs::rename(best, run / "checkpoints" / "best.old-1-0");
  reopen();
  EXPECT_EQ(model::load_checkpoint(best).state.step, 4);
  EXPECT_FALSE(fs::exists(run / "checkpoints" / "best.old-1-0"));
  // Up to date: left alone (the same folder, not made again).
  const ino_t made = inode(best);
  {
    model::CheckpointManager mgr(run, 2);
    mgr.save(small_checkpoint(5, 4, 4));
  }
  reopen();
  EXPECT_EQ(model::load_checkpoint(best).state.step, 4);
  EXPECT_EQ(inode(best), made);
  // The recorded step pruned (nothing to make best/ from) or no best yet: nothing happens, nothing throws.
  {
    model::CheckpointManager mgr(run, 2);
    mgr.save(small_checkpoint(6, 4, 5));  // prunes step 4
  }
  fs::remove_all(best);
  EXPECT_NO_THROW(reopen());
  EXPECT_FALSE(fs::exists(best));
  {
    model::CheckpointManager mgr(run, 2);
    mgr.save(small_checkpoint(7, -1, 6));
  }
  EXPECT_NO_THROW(reopen());
  EXPECT_FALSE(fs::exists(best));
}

}  // namespace
}  // namespace kg::train
