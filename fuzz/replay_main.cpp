// Runs a fuzz target without libFuzzer (any compiler): each given file (or every file of a given folder) as
// it is, then --mutations deterministic mutations of it (bytes flipped, set to edge values, removed,
// duplicated; truncations). The test suite's smoke run; scripts/fuzz.sh runs the libFuzzer builds for the
// long runs.
//   kg_fuzz_replay_<target> [--mutations N] [--seed S] FILE|DIR...
#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <random>
#include <string>
#include <vector>

#include "fuzz_input.h"

namespace {

std::vector<uint8_t> read_file(const std::filesystem::path& p) {
  std::ifstream f(p, std::ios::binary);
  return std::vector<uint8_t>(std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>());
}

void mutate(std::vector<uint8_t>& b, std::mt19937_64& g) {
  static const uint8_t edge[] = {0x00, 0x01, 0x7f, 0x80, 0xff, '-', '9', 'e', '.', ',', '\n', '"', '{', '['};
  const int ops = 1 + static_cast<int>(g() % 4);
  for (int k = 0; k < ops; ++k) {
    if (b.empty()) {
      b.push_back(static_cast<uint8_t>(g()));
      continue;
    }
    const size_t at = g() % b.size();
    switch (g() % 6) {
      case 0: b[at] ^= static_cast<uint8_t>(1u << (g() % 8)); break;
      case 1: b[at] = edge[g() % sizeof(edge)]; break;
      case 2: b.erase(b.begin() + static_cast<std::ptrdiff_t>(at)); break;
      case 3: b.insert(b.begin() + static_cast<std::ptrdiff_t>(at), edge[g() % sizeof(edge)]); break;
      case 4: b.resize(at); break;
      default: {  // copy a run of bytes over another place
        const size_t from = g() % b.size(), len = 1 + g() % std::min<size_t>(16, b.size() - from);
        for (size_t i = 0; i < len && at + i < b.size(); ++i) b[at + i] = b[from + i];
      }
    }
  }
}

}  // namespace

int main(int argc, char** argv) {
  long mutations = 0;
  unsigned long long seed = 1;
  std::vector<std::filesystem::path> files;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if ((a == "--mutations" || a == "--seed") && i + 1 < argc) {
      char* end = nullptr;
      const long long v = std::strtoll(argv[++i], &end, 10);
      if (*end != '\0' || v < 0) {
        std::fprintf(stderr, "%s: %s expects a number >= 0, got '%s'\n", argv[0], a.c_str(), argv[i]);
        return 2;
      }
      if (a == "--mutations")
        mutations = static_cast<long>(v);
      else
        seed = static_cast<unsigned long long>(v);
      continue;
    }
    std::error_code ec;
    if (std::filesystem::is_directory(a, ec)) {
      for (const auto& e : std::filesystem::directory_iterator(a))
        if (e.is_regular_file()) files.push_back(e.path());
    } else if (std::filesystem::is_regular_file(a, ec)) {
      files.push_back(a);
    } else {
      std::fprintf(stderr, "%s: no file or folder '%s'\n", argv[0], a.c_str());
      return 2;
    }
  }
  if (files.empty()) {
    std::fprintf(stderr, "usage: %s [--mutations N] [--seed S] FILE|DIR... (no input given)\n", argv[0]);
    return 2;
  }
  std::sort(files.begin(), files.end());
  std::mt19937_64 g(seed);
  long runs = 0;
  for (const auto& f : files) {
    const std::vector<uint8_t> original = read_file(f);
    LLVMFuzzerTestOneInput(original.data(), original.size());
    ++runs;
    for (long m = 0; m < mutations; ++m) {
      std::vector<uint8_t> b = original;
      mutate(b, g);
      LLVMFuzzerTestOneInput(b.data(), b.size());
      ++runs;
    }
  }
  std::printf("%s: %ld inputs from %zu files, no crash\n", argv[0], runs, files.size());
  return 0;
}
