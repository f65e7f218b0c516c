// Checkpoint directories (see checkpoint.h): temp directory + rename, verification on load, run-dir
// management.
#include "model/checkpoint.h"

#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdio>
#include <limits>

#include "core/atomic_file.h"
#include "core/check.h"
#include "core/random.h"

#ifndef KG_VERSION_STRING
#define KG_VERSION_STRING "unknown"
#endif

namespace kg::model {

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

constexpr const char* kFormat = "kgpose-checkpoint";
constexpr int kFormatVersion = 1;
constexpr const char* kModelFile = "model.safetensors";
constexpr const char* kOptimFile = "optimizer.safetensors";
constexpr const char* kStateFile = "state.json";
constexpr const char* kStepPrefix = "step-";

void fsync_path(const fs::path& p, bool dir) {
  const int fd = ::open(p.c_str(), dir ? (O_RDONLY | O_DIRECTORY) : O_RDONLY);
  if (fd >= 0) {
    ::fsync(fd);
    ::close(fd);
  }
}

fs::path temp_sibling(const fs::path& dir, const char* kind) {
  static std::atomic<uint64_t> counter{0};
  return dir.parent_path() / (dir.filename().string() + "." + kind + "-" + std::to_string(::getpid()) + "-" +
                              std::to_string(counter++));
}

bool is_temp_name(const std::string& name) {
  return name.find(".tmp-") != std::string::npos || name.find(".old-") != std::string::npos;
}

// step-000001234 -> 1234, else -1.
int64_t step_of(const std::string& name) {
  if (name.rfind(kStepPrefix, 0) != 0 || is_temp_name(name)) return -1;
  const std::string digits = name.substr(std::string(kStepPrefix).size());
  if (digits.empty() || !std::all_of(digits.begin(), digits.end(), ::isdigit)) return -1;
  return std::stoll(digits);
}

json state_to_json(const TrainingState& s, uintmax_t model_bytes, uintmax_t optim_bytes) {
  return {{"format", kFormat},
          {"format_version", kFormatVersion},
          {"kgpose_version", s.kgpose_version},
          {"step", s.step},
          {"epoch", s.epoch},
          {"scheduler", s.scheduler},
          {"rngs", s.rngs},
          {"config_yaml", s.config_yaml},
          {"extra", s.extra},
          {"files", {{kModelFile, model_bytes}, {kOptimFile, optim_bytes}}}};
}

// The largest step (and epoch) a checkpoint may record: step folders have 9 digits.
constexpr int64_t kMaxStep = 999999999;

// j[key] as an integer in [lo, hi]; `what` names state.json's field in errors.
int64_t int_field(const fs::path& dir, const json& j, const std::string& what, int64_t lo, int64_t hi) {
  KG_CHECK(j.is_number_integer(), "checkpoint ", dir, ": ", kStateFile, ": '", what,
           "' must be an integer, got ", j.dump());
  bool in_range = false;
  if (j.is_number_unsigned()) {  // non-negative: may not fit an int64_t
    const uint64_t u = j.get<uint64_t>();
    in_range = hi >= 0 && u <= static_cast<uint64_t>(hi) && static_cast<int64_t>(u) >= lo;
  } else {
    in_range = j.get<int64_t>() >= lo && j.get<int64_t>() <= hi;
  }
  KG_CHECK(in_range, "checkpoint ", dir, ": ", kStateFile, ": '", what, "' = ", j.dump(),
           " is out of range (expected ", lo, "..", hi, ")");
  return j.get<int64_t>();
}

// Types and ranges of every field a trainer reads back (a hand-edited or damaged state.json must not run
// extra steps, write step folders with negative numbers, or stop at once with exit code 0).
void check_state_fields(const fs::path& dir, const json& j) {
  for (const char* key : {"step", "epoch"})
    KG_CHECK(j.contains(key), "checkpoint ", dir, ": ", kStateFile, " lacks '", key, "'");
  const int64_t step = int_field(dir, j["step"], "step", 0, kMaxStep);
  int_field(dir, j["epoch"], "epoch", 0, kMaxStep);
  const int64_t named = step_of(dir.filename().string());
  KG_CHECK(named < 0 || named == step, "checkpoint ", dir, ": ", kStateFile, " records step ", step,
           " but the folder is named for step ", named);
  auto need_type = [&](const char* key, bool ok, const char* expected) {
    KG_CHECK(ok, "checkpoint ", dir, ": ", kStateFile, ": '", key, "' must be ", expected, ", got ",
             j[key].dump());
  };
  if (j.contains("scheduler"))
    need_type("scheduler", j["scheduler"].is_null() || j["scheduler"].is_object(), "an object or null");
  for (const char* key : {"config_yaml", "kgpose_version"})
    if (j.contains(key)) need_type(key, j[key].is_string(), "a string");
  if (!j.contains("extra")) return;
  need_type("extra", j["extra"].is_object(), "an object");
  const json& x = j["extra"];
  auto opt_int = [&](const char* key, int64_t lo, int64_t hi) -> std::optional<int64_t> {
    if (!x.contains(key)) return std::nullopt;
    return int_field(dir, x[key], std::string("extra.") + key, lo, hi);
  };
  const auto per_epoch = opt_int("steps_per_epoch", 1, kMaxStep);
  const auto batch = opt_int("batch_in_epoch", 0, kMaxStep);
  KG_CHECK(!per_epoch || !batch || *batch <= *per_epoch, "checkpoint ", dir, ": ", kStateFile,
           ": 'extra.batch_in_epoch' = ", *batch, " exceeds 'extra.steps_per_epoch' = ", *per_epoch);
  opt_int("total_steps", 0, std::numeric_limits<int64_t>::max());
  opt_int("best_step", -1, step);
  opt_int("world_size", 1, 1 << 20);
  if (x.contains("data_seed"))
    KG_CHECK(x["data_seed"].is_number_unsigned(), "checkpoint ", dir, ": ", kStateFile,
             ": 'extra.data_seed' must be a non-negative integer, got ", x["data_seed"].dump());
  if (x.contains("best_adds_auc"))
    KG_CHECK(x["best_adds_auc"].is_number() && std::isfinite(x["best_adds_auc"].get<double>()) &&
                 x["best_adds_auc"].get<double>() <= 100,
             "checkpoint ", dir, ": ", kStateFile,
             ": 'extra.best_adds_auc' must be a number <= 100 (-1: none), got ", x["best_adds_auc"].dump());
}

json read_state_unguarded(const fs::path& dir) {
  KG_CHECK(fs::is_directory(dir), "checkpoint ", dir, " does not exist or is not a directory");
  const fs::path sp = dir / kStateFile;
  if (!fs::exists(sp) && fs::is_directory(dir / "checkpoints")) {
    // A run directory where a checkpoint was expected (kgpose_eval --checkpoint RUN, kgpose_infer).
    std::optional<fs::path> latest = find_latest_checkpoint(dir);
    KG_FAIL(dir, " is a run directory, not a checkpoint: ",
            latest ? "its latest checkpoint is " + latest->string() + "; give that folder (or " +
                         (dir / "checkpoints" / "best").string() + ")"
                   : "it holds no complete checkpoint under " + (dir / "checkpoints").string());
  }
  KG_CHECK(fs::exists(sp), "checkpoint ", dir, " is incomplete: ", kStateFile,
           " is missing (an interrupted write? state.json is written last)");
  json j;
  try {
    j = json::parse(read_text_file(sp));
  } catch (const json::exception& e) {
    KG_FAIL("checkpoint ", dir, " is corrupt: ", kStateFile, " is not valid JSON: ", e.what());
  }
  KG_CHECK(j.is_object() && j.value("format", "") == kFormat, "checkpoint ", dir, ": ", kStateFile,
           " is not a kgpose checkpoint state (format != ", kFormat, ")");
  KG_CHECK(j.value("format_version", 0) == kFormatVersion, "checkpoint ", dir, ": format_version ",
           j.value("format_version", 0), " is not supported (expected ", kFormatVersion, ")");
  check_state_fields(dir, j);
  KG_CHECK(j.contains("files") && j["files"].is_object(), "checkpoint ", dir, ": ", kStateFile,
           " lacks 'files'");
  for (const char* f : {kModelFile, kOptimFile}) {
    const fs::path p = dir / f;
    KG_CHECK(fs::exists(p), "checkpoint ", dir, " is incomplete: ", f, " is missing");
    KG_CHECK(j["files"].contains(f) && j["files"][f].is_number_unsigned(), "checkpoint ", dir, ": ",
             kStateFile, " does not record the size of ", f);
    const uintmax_t want = j["files"][f].get<uintmax_t>();
    const uintmax_t have = fs::file_size(p);
    KG_CHECK(have == want, "checkpoint ", dir, " is incomplete: ", f, " has ", have, " bytes, ", kStateFile,
             " records ", want);
  }
  if (j.contains("rngs")) {
    KG_CHECK(j["rngs"].is_object(), "checkpoint ", dir, ": 'rngs' must be an object");
    for (const auto& [name, v] : j["rngs"].items()) {
      KG_CHECK(v.is_string(), "checkpoint ", dir, ": RNG state '", name, "' is not a string");
      try {
        (void)Generator::from_string(v.get<std::string>());
      } catch (const Error& e) {
        KG_FAIL("checkpoint ", dir, ": RNG state '", name, "' is corrupt: ", e.what());
      }
    }
  }
  return j;
}

// Parses and checks state.json; returns it with the file sizes it records. File-system errors (a symlink
// loop, an over-long name, no permission) become kg::Error naming the path.
json read_state(const fs::path& dir) {
  try {
    return read_state_unguarded(dir);
  } catch (const fs::filesystem_error& e) {
    KG_FAIL("checkpoint ", dir, ": cannot access ", e.path1(), ": ", e.code().message());
  }
}

}  // namespace

std::string kgpose_version() { return KG_VERSION_STRING; }

void save_checkpoint(const fs::path& dir_in, const Checkpoint& ck) {
  const fs::path dir = dir_in.has_filename() ? dir_in : dir_in.parent_path();
  const fs::path parent = dir.has_parent_path() ? dir.parent_path() : fs::path(".");
  KG_CHECK(fs::is_directory(parent), "cannot write checkpoint ", dir, ": folder ", parent, " does not exist");
  const fs::path tmp = temp_sibling(dir, "tmp");
  std::error_code ec;
  try {
    fs::create_directory(tmp);
    save_safetensors(tmp / kModelFile, ck.model, {{"format", "kgpose-weights"}});
    save_safetensors(tmp / kOptimFile, ck.optimizer, ck.optimizer_meta);
    TrainingState st = ck.state;
    st.kgpose_version = kgpose_version();
    const json j = state_to_json(st, fs::file_size(tmp / kModelFile), fs::file_size(tmp / kOptimFile));
    write_text_atomically(tmp / kStateFile, j.dump(2) + "\n");  // last: the directory is complete now
    fsync_path(tmp, true);
  } catch (const std::exception& e) {
    fs::remove_all(tmp, ec);
    KG_FAIL("writing checkpoint ", dir, " failed: ", e.what());
  }
  fs::path old;
  if (fs::exists(dir)) {
    old = temp_sibling(dir, "old");
    fs::rename(dir, old, ec);
    if (ec) {
      std::error_code ec2;
      fs::remove_all(tmp, ec2);
      KG_FAIL("writing checkpoint ", dir, " failed: cannot move the previous one aside: ", ec.message());
    }
  }
  fs::rename(tmp, dir, ec);
  if (ec) {
    std::error_code ec2;
    if (!old.empty()) fs::rename(old, dir, ec2);
    fs::remove_all(tmp, ec2);
    KG_FAIL("writing checkpoint ", dir, " failed: rename from ", tmp, ": ", ec.message());
  }
  fsync_path(parent, true);
  if (!old.empty()) fs::remove_all(old, ec);
}

void verify_checkpoint(const fs::path& dir) { (void)read_state(dir); }

Checkpoint load_checkpoint(const fs::path& dir) {
  const json j = read_state(dir);
  Checkpoint ck;
  ck.model = load_safetensors(dir / kModelFile);
  ck.optimizer = load_safetensors(dir / kOptimFile, &ck.optimizer_meta);
  TrainingState& s = ck.state;
  try {
    s.step = j.at("step").get<int64_t>();
    s.epoch = j.at("epoch").get<int64_t>();
    s.scheduler = j.value("scheduler", json());
    if (j.contains("rngs")) s.rngs = j.at("rngs").get<std::map<std::string, std::string>>();
    s.config_yaml = j.value("config_yaml", std::string());
    s.kgpose_version = j.value("kgpose_version", std::string());
    s.extra = j.value("extra", json::object());
  } catch (const json::exception& e) {
    KG_FAIL("checkpoint ", dir, ": ", kStateFile, " has a field of the wrong type: ", e.what());
  }
  return ck;
}

std::optional<fs::path> find_latest_checkpoint(const fs::path& run_dir, std::string* skipped) {
  std::vector<SkippedCheckpoint> list;
  std::optional<fs::path> found = find_latest_checkpoint(run_dir, &list);
  if (skipped)
    for (const SkippedCheckpoint& s : list) *skipped += s.reason + "\n";
  return found;
}

std::optional<fs::path> find_latest_checkpoint(const fs::path& run_dir,
                                               std::vector<SkippedCheckpoint>* skipped) {
  const fs::path cdir = run_dir / "checkpoints";
  if (!fs::is_directory(cdir)) return std::nullopt;
  std::vector<std::pair<int64_t, fs::path>> found;
  for (const auto& e : fs::directory_iterator(cdir)) {
    const int64_t s = step_of(e.path().filename().string());
    if (s >= 0 && e.is_directory()) found.emplace_back(s, e.path());
  }
  std::sort(found.begin(), found.end());
  for (auto it = found.rbegin(); it != found.rend(); ++it) {
    try {
      verify_checkpoint(it->second);
      return it->second;
    } catch (const Error& e) {
      if (skipped) skipped->push_back({it->second, e.what()});
    }
  }
  return std::nullopt;
}

fs::path set_aside_damaged_checkpoint(const fs::path& dir) {
  const fs::path base = dir.has_filename() ? dir : dir.parent_path();
  fs::path to = base.string() + ".damaged";
  for (int n = 2; fs::exists(fs::symlink_status(to)); ++n)
    to = base.string() + ".damaged-" + std::to_string(n);
  std::error_code ec;
  fs::rename(base, to, ec);
  KG_CHECK(!ec, "cannot move the damaged checkpoint ", base, " aside to ", to, ": ", ec.message());
  return to;
}

void check_finite_tensors(const TensorMap& tensors, const std::string& file) {
  for (const auto& [name, t] : tensors) {
    if (!is_floating(t.dtype())) continue;
    const std::vector<double> v = t.contiguous().to_vector<double>();
    int64_t bad = 0, first = -1;
    for (size_t i = 0; i < v.size(); ++i)
      if (!std::isfinite(v[i])) {
        if (first < 0) first = static_cast<int64_t>(i);
        ++bad;
      }
    KG_CHECK(bad == 0, file, ": tensor '", name, "' ", shape_str(t.shape()), " holds ", bad,
             " non-finite value(s) (NaN or infinity; the first at flat index ", first, ", ",
             v[static_cast<size_t>(first)], "): the weights are damaged or come from a diverged run");
  }
}

namespace {

// The step a checkpoint folder's state.json records, or -1 when it is missing or damaged.
int64_t recorded_step(const fs::path& dir) {
  try {
    return read_state(dir).at("step").get<int64_t>();
  } catch (const std::exception&) {
    return -1;
  }
}

// A process killed between writing the step checkpoint that set a new best (its extra.best_step is its own
// step) and the end of mark_best() leaves best/ missing (killed after moving the previous one aside) or
// holding an older step, while the checkpoints record the new one; a resumed run does not validate that epoch
// again, so best/ would stay wrong for good (and with keep_last the only copy of those weights is pruned
// soon). The best_step of the checkpoint a resume continues from (find_latest_checkpoint()) says which step
// best/ must hold: when best/ does not hold it and that step's checkpoint is still there, best/ is made from
// it again (as mark_best() would).
void complete_interrupted_best(const fs::path& run_dir, CheckpointManager& mgr) {
  const std::optional<fs::path> newest = find_latest_checkpoint(run_dir);  // the one a resume continues from
  if (!newest) return;
  const json state = read_state(*newest);
  if (!state.contains("extra") || !state["extra"].contains("best_step")) return;
  const int64_t best_step = state["extra"]["best_step"].get<int64_t>();
  if (best_step < 0 || recorded_step(mgr.best_dir()) == best_step) return;
  const fs::path src = mgr.dir_for_step(best_step);
  if (recorded_step(src) != best_step) return;  // pruned or damaged: nothing to restore best/ from
  mgr.mark_best(src);
}

}  // namespace

CheckpointManager::CheckpointManager(fs::path run_dir, int64_t keep_last)
    : run_dir_(std::move(run_dir)), ckpt_dir_(run_dir_ / "checkpoints"), keep_last_(keep_last) {
  KG_CHECK(keep_last >= 1, "CheckpointManager: keep_last must be >= 1, got ", keep_last);
  std::error_code ec;
  fs::create_directories(ckpt_dir_, ec);
  KG_CHECK(!ec, "cannot create ", ckpt_dir_, ": ", ec.message());
  // Leftovers of a crash during a save: never complete, never referenced.
  for (const auto& e : fs::directory_iterator(ckpt_dir_))
    if (is_temp_name(e.path().filename().string())) fs::remove_all(e.path(), ec);
  complete_interrupted_best(run_dir_, *this);
}

fs::path CheckpointManager::dir_for_step(int64_t step) const {
  KG_CHECK(step >= 0 && step <= kMaxStep, "checkpoint step ", step, " is out of range (expected 0..",
           kMaxStep, ")");
  char buf[32];
  std::snprintf(buf, sizeof buf, "%s%09lld", kStepPrefix, static_cast<long long>(step));
  return ckpt_dir_ / buf;
}

std::vector<fs::path> CheckpointManager::list() const {
  std::vector<std::pair<int64_t, fs::path>> found;
  for (const auto& e : fs::directory_iterator(ckpt_dir_)) {
    const int64_t s = step_of(e.path().filename().string());
    if (s >= 0 && e.is_directory()) found.emplace_back(s, e.path());
  }
  std::sort(found.begin(), found.end());
  std::vector<fs::path> out;
  for (auto& f : found) out.push_back(f.second);
  return out;
}

fs::path CheckpointManager::save(const Checkpoint& ck) {
  const fs::path dir = dir_for_step(ck.state.step);
  save_checkpoint(dir, ck);
  prune();
  return dir;
}

void CheckpointManager::prune() {
  std::vector<fs::path> all = list();
  std::error_code ec;
  for (size_t i = 0; i + static_cast<size_t>(keep_last_) < all.size(); ++i) fs::remove_all(all[i], ec);
}

void CheckpointManager::mark_best(const fs::path& src) {
  verify_checkpoint(src);
  const fs::path dst = best_dir();
  const fs::path tmp = temp_sibling(dst, "tmp");
  std::error_code ec;
  fs::create_directory(tmp, ec);
  KG_CHECK(!ec, "cannot create ", tmp, ": ", ec.message());
  for (const char* f : {kModelFile, kOptimFile, kStateFile}) {
    fs::create_hard_link(src / f, tmp / f, ec);
    if (ec) {
      ec.clear();
      fs::copy_file(src / f, tmp / f, ec);
      if (ec) {
        std::error_code ec2;
        fs::remove_all(tmp, ec2);
        KG_FAIL("cannot copy ", src / f, " to ", tmp, ": ", ec.message());
      }
      fsync_path(tmp / f, false);
    }
  }
  fsync_path(tmp, true);
  fs::path old;
  if (fs::exists(dst)) {
    old = temp_sibling(dst, "old");
    fs::rename(dst, old, ec);
    KG_CHECK(!ec, "cannot replace ", dst, ": ", ec.message());
  }
  fs::rename(tmp, dst, ec);
  KG_CHECK(!ec, "cannot rename ", tmp, " to ", dst, ": ", ec.message());
  fsync_path(ckpt_dir_, true);
  if (!old.empty()) fs::remove_all(old, ec);
}

}  // namespace kg::model
