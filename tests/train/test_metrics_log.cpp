// metrics.jsonl, TensorBoard event files (round trip through our reader, CRC checks) and the progress bar.
#include <gtest/gtest.h>

#include <atomic>
#include <filesystem>
#include <fstream>
#include <sstream>

#include <unistd.h>

#include "core/atomic_file.h"
#include "core/check.h"
#include "train/metrics_log.h"

#include "test_util.h"

namespace kg::train {
namespace {

namespace fs = std::filesystem;

using kg::test::TempDir;

TEST(MetricsLog, JsonlAppendsOneObjectPerLine) {
  TempDir tmp;
  const fs::path p = tmp.path / "metrics.jsonl";
  {
    JsonlWriter w(p);
    w.write({{"step", 1}, {"loss", 0.5}});
    // Flushed: visible before the writer closes.
    EXPECT_EQ(read_text_file(p), "{\"loss\":0.5,\"step\":1}\n");
  }
  {
    JsonlWriter w(p);  // appends on resume
    w.write({{"step", 2}, {"name", "x"}});
  }
  std::istringstream in(read_text_file(p));
  std::string line;
  int n = 0;
  while (std::getline(in, line)) {
    auto j = nlohmann::json::parse(line);
    EXPECT_EQ(j["step"], ++n);
  }
  EXPECT_EQ(n, 2);
  EXPECT_THROW(JsonlWriter(tmp.path / "missing_dir" / "m.jsonl"), Error);
}

TEST(MetricsLog, Crc32cKnownValues) {
  // RFC 3720 test vector: 32 bytes of zeros -> 0x8a9136aa; "123456789" -> 0xe3069283.
  const std::string zeros(32, '\0');
  EXPECT_EQ(crc32c(zeros.data(), zeros.size()), 0x8a9136aau);
  EXPECT_EQ(crc32c("123456789", 9), 0xe3069283u);
}

TEST(MetricsLog, TfeventsRoundTrip) {
  TempDir tmp;
  fs::path path;
  {
    TensorBoardWriter tb(tmp.path / "tb");
    path = tb.path();
    EXPECT_NE(path.filename().string().find("events.out.tfevents."), std::string::npos);
    tb.add_scalar("loss/total", 1.25, 0, 1000.5);
    tb.add_scalars({{"loss/seg", 0.5}, {"lr", 1e-3}}, 300, 1001.0);
    tb.add_scalar("big_step", -2.0, (int64_t(1) << 40), 1002.0);
  }
  const auto ev = read_tfevents(path);
  ASSERT_EQ(ev.size(), 4u);
  EXPECT_EQ(ev[0].file_version, "brain.Event:2");
  EXPECT_GT(ev[0].wall_time, 1.6e9);
  EXPECT_EQ(ev[1].step, 0);
  EXPECT_EQ(ev[1].wall_time, 1000.5);
  ASSERT_EQ(ev[1].scalars.size(), 1u);
  EXPECT_EQ(ev[1].scalars[0].first, "loss/total");
  EXPECT_EQ(ev[1].scalars[0].second, 1.25f);
  EXPECT_EQ(ev[2].step, 300);
  ASSERT_EQ(ev[2].scalars.size(), 2u);
  EXPECT_EQ(ev[2].scalars[0].first, "loss/seg");
  EXPECT_EQ(ev[2].scalars[1].first, "lr");
  EXPECT_EQ(ev[2].scalars[1].second, 1e-3f);
  EXPECT_EQ(ev[3].step, int64_t(1) << 40);
  EXPECT_EQ(ev[3].scalars[0].second, -2.0f);
}

TEST(MetricsLog, TfeventsReaderRejectsDamage) {
  TempDir tmp;
  fs::path path;
  {
    TensorBoardWriter tb(tmp.path);
    path = tb.path();
    tb.add_scalar("a", 1.0, 1, 5.0);
  }
  std::string bytes = read_text_file(path);
  std::string flipped = bytes;
  flipped[flipped.size() - 6] ^= 0x01;  // inside the last record's data
  { std::ofstream(path, std::ios::binary) << flipped; }
  try {
    read_tfevents(path);
    FAIL() << "a flipped bit went unnoticed";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("record 1: data CRC mismatch"), std::string::npos) << e.what();
  }
  { std::ofstream(path, std::ios::binary) << bytes.substr(0, bytes.size() - 3); }
  try {
    read_tfevents(path);
    FAIL() << "a truncated file went unnoticed";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("truncated"), std::string::npos) << e.what();
  }
}

TEST(ProgressBar, PlainLinesWhenNotATerminal) {
  std::ostringstream out;
  ProgressBar bar(100, out, /*tty=*/0, /*plain_every=*/10);
  double t = 0;
  bar.set_clock([&] { return t; });
  for (int s = 1; s <= 20; ++s) {
    t += 0.5;
    bar.update(s, 0, {{"loss", 1.5}, {"seg", 0.25}}, 1e-3, 8.0);
  }
  const std::string s = out.str();
  EXPECT_EQ(s.find('\r'), std::string::npos);
  EXPECT_EQ(std::count(s.begin(), s.end(), '\n'), 2);  // steps 10 and 20
  EXPECT_NE(s.find("step 10/100"), std::string::npos) << s;
  EXPECT_NE(s.find("step 20/100"), std::string::npos) << s;
  // 0.5 s per step, 80 steps left -> 40 s.
  EXPECT_NE(s.find("eta 40s"), std::string::npos) << s;
  EXPECT_NE(s.find("loss 1.5"), std::string::npos) << s;
  EXPECT_NE(s.find("seg 0.25"), std::string::npos) << s;
  EXPECT_NE(s.find("lr 1.000e-03"), std::string::npos) << s;
  EXPECT_NE(s.find("8.0 samples/s"), std::string::npos) << s;
}

TEST(ProgressBar, NotesGetALineOfTheirOwn) {
  std::ostringstream plain, tty;
  ProgressBar a(10, plain, /*tty=*/0, /*plain_every=*/1), b(10, tty, /*tty=*/1);
  for (ProgressBar* p : {&a, &b}) {
    p->update(1, 0, {{"total", 1.0}}, 1e-3, 5.0);
    p->note("validation at step 1: ADD-S AUC 50.0");
    p->update(2, 0, {{"total", 1.0}}, 1e-3, 5.0);
  }
  EXPECT_NE(plain.str().find("samples/s\nvalidation at step 1: ADD-S AUC 50.0\nepoch 0 step 2"),
            std::string::npos)
      << plain.str();
  // On a terminal: the in-place line is cleared, the note printed, and the bar redrawn right away.
  EXPECT_NE(tty.str().find("\r\x1b[Kvalidation at step 1: ADD-S AUC 50.0\n\repoch 0 step 2"),
            std::string::npos)
      << tty.str();
}

TEST(ProgressBar, RedrawsInPlaceOnATerminal) {
  std::ostringstream out;
  ProgressBar bar(4, out, /*tty=*/1);
  double t = 0;
  bar.set_clock([&] { return t; });
  for (int s = 1; s <= 4; ++s) {
    t += 1.0;
    bar.update(s, 1, {{"loss", 2.0}}, 0.01, 4.0);
  }
  bar.finish();
  const std::string s = out.str();
  EXPECT_EQ(std::count(s.begin(), s.end(), '\r'), 4);
  EXPECT_EQ(std::count(s.begin(), s.end(), '\n'), 1);
  EXPECT_NE(s.find("[####################]"), std::string::npos) << s;
  EXPECT_EQ(ProgressBar::format_duration(3723), "1h02m03s");
  EXPECT_EQ(ProgressBar::format_duration(65), "1m05s");
}

}  // namespace
}  // namespace kg::train
