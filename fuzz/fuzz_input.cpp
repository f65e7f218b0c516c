#include "fuzz_input.h"

#include <cstdio>
#include <cstdlib>
#include <fstream>

#include <unistd.h>

namespace kg::fuzz {

std::filesystem::path scratch_path(const std::string& suffix) {
  return std::filesystem::temp_directory_path() / ("kg_fuzz_" + std::to_string(::getpid()) + suffix);
}

void write_bytes(const std::filesystem::path& path, const uint8_t* data, size_t size) {
  std::ofstream f(path, std::ios::binary | std::ios::trunc);
  f.write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
  f.close();
  if (!f) {
    std::fprintf(stderr, "fuzz: cannot write the scratch file %s\n", path.c_str());
    std::abort();
  }
}

}  // namespace kg::fuzz
