// RunDirLock: the exclusive lock a training process holds on its run directory (one writer per run).
#pragma once

#include <filesystem>
#include <string>

namespace kg::train {

/// An exclusive advisory lock (flock(2)) on <run_dir>/.kgpose_train.lock, held from construction to
/// destruction. The file records the holder ("pid <pid> on <host> since <UTC time>") for the refusal message.
/// The kernel releases the lock when the holder exits or crashes (even on SIGKILL), so a lock file left
/// behind by a dead process is stale and is simply taken over: there is never a lock to delete by hand.
///
/// Throws kg::Error when another process (or another RunDirLock in this one) holds the lock, naming the run
/// directory and the holder, or when the directory or the lock file cannot be created.
class RunDirLock {
 public:
  explicit RunDirLock(const std::filesystem::path& run_dir);
  ~RunDirLock();
  RunDirLock(const RunDirLock&) = delete;
  RunDirLock& operator=(const RunDirLock&) = delete;

  /// The lock file's path.
  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_;
  int fd_ = -1;
};

/// The lock file's name inside a run directory.
inline constexpr const char* kRunLockFile = ".kgpose_train.lock";

}  // namespace kg::train
