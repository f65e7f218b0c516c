// Atomic file writes (temp + fsync + rename) and whole-file reads.
#include "core/atomic_file.h"

#include <fcntl.h>

#include <atomic>
#include <fstream>
#include <sstream>
#include <system_error>

#include <unistd.h>

#include "core/check.h"

namespace kg {

namespace fs = std::filesystem;

void write_atomically(const fs::path& target, const std::function<void(const fs::path& tmp)>& write) {
  static std::atomic<uint64_t> counter{0};
  // Keep the extension last: some writers (OpenImageIO, matio) choose the format from it.
  const fs::path dir = target.has_parent_path() ? target.parent_path() : fs::path(".");
  KG_CHECK(fs::is_directory(dir), "cannot write ", target, ": folder ", dir, " does not exist");
  const std::string tag = ".tmp" + std::to_string(::getpid()) + "_" + std::to_string(counter++);
  const fs::path tmp = dir / (target.stem().string() + tag + target.extension().string());
  try {
    write(tmp);
  } catch (const std::exception& e) {
    std::error_code ec;
    fs::remove(tmp, ec);
    KG_FAIL("writing ", target, " failed: ", e.what());
  }
  // Flush the data to disk before the rename makes it visible, so a crash leaves the old file or the new
  // one, never a truncated one.
  if (int fd = ::open(tmp.c_str(), O_RDONLY); fd >= 0) {
    ::fsync(fd);
    ::close(fd);
  }
  std::error_code ec;
  fs::rename(tmp, target, ec);
  if (ec) {
    std::error_code ec2;
    fs::remove(tmp, ec2);
    KG_FAIL("writing ", target, " failed: rename from ", tmp, ": ", ec.message());
  }
  if (int fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY); fd >= 0) {
    ::fsync(fd);
    ::close(fd);
  }
}

void write_text_atomically(const fs::path& target, const std::string& text) {
  write_atomically(target, [&](const fs::path& tmp) {
    std::ofstream out(tmp, std::ios::binary);
    KG_CHECK(out, "cannot open ", tmp, " for writing");
    out << text;
    out.close();
    KG_CHECK(out, "write error on ", tmp);
  });
}

std::string read_text_file(const fs::path& path) {
  std::error_code ec;
  const fs::file_status st = fs::status(path, ec);
  KG_CHECK(st.type() != fs::file_type::not_found, "missing file ", path);
  KG_CHECK(!ec, "cannot access ", path, ": ", ec.message());
  KG_CHECK(st.type() != fs::file_type::directory, path, " is a directory, expected a file");
  std::ifstream in(path, std::ios::binary);
  KG_CHECK(in, "cannot open ", path, " for reading");
  std::ostringstream ss;
  ss << in.rdbuf();
  KG_CHECK(!in.bad(), "read error on ", path);
  return ss.str();
}

}  // namespace kg
