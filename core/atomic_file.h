// Atomic output files (temp + fsync + rename) and whole-file reads: how kgpose writes anything a user keeps.
#pragma once

#include <filesystem>
#include <functional>
#include <string>

namespace kg {

/// Calls write(tmp) with a fresh temporary path in the same folder as `target`, then renames tmp onto target,
/// so readers never see a half-written file. If write throws or the rename fails, tmp is removed and a
/// kg::Error naming `target` is thrown (the original exception's message is kept).
void write_atomically(const std::filesystem::path& target,
                      const std::function<void(const std::filesystem::path& tmp)>& write);

/// Writes `text` to `target` atomically (see write_atomically).
void write_text_atomically(const std::filesystem::path& target, const std::string& text);

/// Reads a whole text file; throws kg::Error naming the file when it is missing or unreadable.
std::string read_text_file(const std::filesystem::path& path);

}  // namespace kg
