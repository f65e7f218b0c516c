// Checkpoint directories (see checkpoint.h): temp directory + rename, verification on load, run-dir management.
#include "train/checkpoint.h"

#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cstdio>

#include "core/atomic_file.h"
#include "core/check.h"
#include "core/random.h"

#ifndef KG_VERSION_STRING
#define KG_VERSION_STRING "unknown"
#endif

namespace kg::train {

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

// Parses and checks state.json; returns it with the file sizes it records.
json read_state(const fs::path& dir) {
  KG_CHECK(fs::is_directory(dir), "checkpoint ", dir, " does not exist or is not a directory");
  const fs::path sp = dir / kStateFile;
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
  for (const char* key : {"step", "epoch"})
    KG_CHECK(j.contains(key) && j[key].is_number_integer(), "checkpoint ", dir, ": ", kStateFile, " lacks '", key,
             "'");
  KG_CHECK(j.contains("files") && j["files"].is_object(), "checkpoint ", dir, ": ", kStateFile, " lacks 'files'");
  for (const char* f : {kModelFile, kOptimFile}) {
    const fs::path p = dir / f;
    KG_CHECK(fs::exists(p), "checkpoint ", dir, " is incomplete: ", f, " is missing");
    KG_CHECK(j["files"].contains(f) && j["files"][f].is_number_unsigned(), "checkpoint ", dir, ": ", kStateFile,
             " does not record the size of ", f);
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
      if (skipped) *skipped += std::string(e.what()) + "\n";
    }
  }
  return std::nullopt;
}

CheckpointManager::CheckpointManager(fs::path run_dir, int64_t keep_last)
    : run_dir_(std::move(run_dir)), ckpt_dir_(run_dir_ / "checkpoints"), keep_last_(keep_last) {
  KG_CHECK(keep_last >= 1, "CheckpointManager: keep_last must be >= 1, got ", keep_last);
  std::error_code ec;
  fs::create_directories(ckpt_dir_, ec);
  KG_CHECK(!ec, "cannot create ", ckpt_dir_, ": ", ec.message());
  // Leftovers of a crash during a save: never complete, never referenced.
  for (const auto& e : fs::directory_iterator(ckpt_dir_))
    if (is_temp_name(e.path().filename().string())) fs::remove_all(e.path(), ec);
}

fs::path CheckpointManager::dir_for_step(int64_t step) const {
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

}  // namespace kg::train
