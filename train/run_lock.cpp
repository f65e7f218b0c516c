// RunDirLock on flock(2): released by the kernel with the last descriptor, so a crashed holder leaves no
// lock.
#include "train/run_lock.h"

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <ctime>
#include <string>

#include "core/check.h"

namespace kg::train {

namespace fs = std::filesystem;

namespace {

// What the holder wrote into the lock file, or a fallback when it cannot be read.
std::string holder_of(int fd) {
  char buf[256] = {};
  const ssize_t n = ::pread(fd, buf, sizeof(buf) - 1, 0);
  std::string s = n > 0 ? std::string(buf, static_cast<size_t>(n)) : std::string();
  while (!s.empty() && (s.back() == '\n' || s.back() == '\r')) s.pop_back();
  return s.empty() ? "a process that has not yet written its pid" : s;
}

std::string describe_self() {
  char host[256] = {};
  if (::gethostname(host, sizeof(host) - 1) != 0) std::strcpy(host, "?");
  const std::time_t now = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&now, &tm);
  char when[32] = {};
  std::strftime(when, sizeof(when), "%Y-%m-%d %H:%M:%S UTC", &tm);
  return "pid " + std::to_string(::getpid()) + " on " + host + " since " + when;
}

}  // namespace

RunDirLock::RunDirLock(const fs::path& run_dir) : path_(run_dir / kRunLockFile) {
  std::error_code ec;
  fs::create_directories(run_dir, ec);
  KG_CHECK(!ec, "cannot create the run directory ", run_dir, ": ", ec.message());
  fd_ = ::open(path_.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  KG_CHECK(fd_ >= 0, "cannot open the run directory's lock file ", path_, ": ", std::strerror(errno));
  if (::flock(fd_, LOCK_EX | LOCK_NB) != 0) {
    const int err = errno;
    const std::string holder = err == EWOULDBLOCK ? holder_of(fd_) : std::string();
    ::close(fd_);
    fd_ = -1;
    KG_CHECK(err != EWOULDBLOCK, "run directory ", run_dir, " is in use by another kgpose_train (", holder,
             "; lock ", path_, "): wait for it to finish, stop it, or choose another --run-dir");
    KG_FAIL("cannot lock the run directory ", run_dir, " (", path_, "): ", std::strerror(err));
  }
  // Ours now (a previous holder's text, if any, is stale): record who holds it.
  const std::string me = describe_self() + "\n";
  if (::ftruncate(fd_, 0) == 0) {
    const ssize_t w = ::pwrite(fd_, me.data(), me.size(), 0);
    (void)w;  // the record is informative only; the flock is the lock
  }
}

RunDirLock::~RunDirLock() {
  if (fd_ < 0) return;
  // Empty the record before unlocking, so that nobody reads a finished process as the holder.
  const int rc = ::ftruncate(fd_, 0);
  (void)rc;  // a leftover record is harmless: without the flock it is stale
  ::flock(fd_, LOCK_UN);
  ::close(fd_);
}

}  // namespace kg::train
