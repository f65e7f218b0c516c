// Shared by the fuzz targets: the parsers under test read files, so each input is written to a scratch file
// of this process first. A target catches kg::Error (the named error every parser must give on bad input);
// any other exception, a crash, a leak or a sanitizer report is a finding.
#pragma once

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <string>

namespace kg::fuzz {

/// A path in the system's temporary folder unique to this process, ending in `suffix` (e.g. "-meta.mat").
std::filesystem::path scratch_path(const std::string& suffix);

/// Writes the bytes to `path` (truncating it). Aborts when it cannot: a fuzzer that silently tests nothing is
/// worse than one that stops.
void write_bytes(const std::filesystem::path& path, const uint8_t* data, size_t size);

}  // namespace kg::fuzz

/// Every target defines this (libFuzzer's entry point; replay_main.cpp calls it without libFuzzer).
extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size);
