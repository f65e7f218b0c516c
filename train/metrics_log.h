// Training logs: metrics.jsonl (one JSON object per line), TensorBoard event files (scalars) and a terminal
// progress bar.
#pragma once

#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <functional>
#include <map>
#include <ostream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace kg::train {

/// Appends one JSON object per line to a file (created if missing), flushing after every line so a crash
/// loses at most the line being written. Throws kg::Error naming the file when it cannot be opened/written.
class JsonlWriter {
 public:
  explicit JsonlWriter(const std::filesystem::path& path);
  ~JsonlWriter();
  JsonlWriter(const JsonlWriter&) = delete;
  JsonlWriter& operator=(const JsonlWriter&) = delete;
  void write(const nlohmann::json& record);
  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_;
  std::FILE* f_ = nullptr;
};

/// CRC-32C (Castagnoli), and TFRecord's masked form ((crc >> 15 | crc << 17) + 0xa282ead8).
uint32_t crc32c(const void* data, size_t n, uint32_t crc = 0);
uint32_t masked_crc32c(const void* data, size_t n);

/// TensorBoard scalar event file "events.out.tfevents.<unix time>.<host>" in `log_dir`. Each record is
/// TFRecord framed (u64 length, masked CRC of the length, the bytes, masked CRC of the bytes) and holds an
/// Event protobuf written by hand: wall_time (1, double), step (2, int64), file_version (3, string) or
/// summary (5: Summary{value (1): {tag (1, string), simple_value (2, float)}}). The first record is the
/// file_version event "brain.Event:2". Every add_scalar is flushed.
class TensorBoardWriter {
 public:
  explicit TensorBoardWriter(const std::filesystem::path& log_dir);
  ~TensorBoardWriter();
  TensorBoardWriter(const TensorBoardWriter&) = delete;
  TensorBoardWriter& operator=(const TensorBoardWriter&) = delete;
  /// One event with one scalar; wall_time < 0 means now.
  void add_scalar(const std::string& tag, double value, int64_t step, double wall_time = -1);
  /// One event with several scalars (one Summary value each).
  void add_scalars(const std::map<std::string, double>& values, int64_t step, double wall_time = -1);
  const std::filesystem::path& path() const { return path_; }

 private:
  void write_record(const std::string& bytes);
  std::filesystem::path path_;
  std::FILE* f_ = nullptr;
};

/// A decoded event (for tests and tools).
struct TfEvent {
  double wall_time = 0;
  int64_t step = 0;
  std::string file_version;
  std::vector<std::pair<std::string, float>> scalars;
};
/// Reads an event file back, checking every length and data CRC; throws kg::Error naming the file and the
/// record index on a truncated record, a CRC mismatch or a malformed protobuf.
std::vector<TfEvent> read_tfevents(const std::filesystem::path& path);

/// A one-line progress display: step/total, bar, ETA, the loss terms, lr and samples/s. On a terminal it
/// redraws one line in place (\r, at most every min_interval seconds); otherwise it prints a plain line every
/// `plain_every` updates (and on the last step), so logs stay readable.
class ProgressBar {
 public:
  /// tty: -1 = detect from `out` being stdout/stderr attached to a terminal.
  ProgressBar(int64_t total_steps, std::ostream& out, int tty = -1, int64_t plain_every = 10);
  /// Reports step `step` (1-based count of finished steps) of total. `terms` are shown in order.
  void update(int64_t step, int64_t epoch, const std::vector<std::pair<std::string, double>>& terms,
              double lr, double samples_per_s);
  /// Ends the in-place line (prints a newline on a terminal).
  void finish();
  /// A line of its own between the progress lines (e.g. a validation result): on a terminal the in-place line
  /// is cleared first and redrawn at the next update.
  void note(const std::string& line);
  /// Seconds since an arbitrary origin; replaceable for tests.
  void set_clock(std::function<double()> clock) { clock_ = std::move(clock); }
  /// "1h02m03s" / "4m05s" / "7s".
  static std::string format_duration(double seconds);
  bool is_tty() const { return tty_; }

 private:
  int64_t total_;
  std::ostream& out_;
  bool tty_;
  int64_t plain_every_;
  std::function<double()> clock_;
  double start_ = -1, last_draw_ = -1e30;
  int64_t first_step_ = 0;
  bool dirty_ = false;
};

}  // namespace kg::train
