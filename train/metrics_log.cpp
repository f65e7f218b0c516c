// metrics.jsonl writer, TensorBoard event files (TFRecord + hand-encoded Event protobuf), progress bar.
#include "train/metrics_log.h"

#include <unistd.h>

#include <array>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstring>
#include <iomanip>
#include <iostream>
#include <sstream>

#include "core/check.h"

namespace kg::train {

namespace fs = std::filesystem;

// ---- JSONL ----

JsonlWriter::JsonlWriter(const fs::path& path) : path_(path) {
  f_ = std::fopen(path.c_str(), "ab");
  KG_CHECK(f_ != nullptr, "cannot open ", path, " for appending: ", std::strerror(errno));
}

JsonlWriter::~JsonlWriter() {
  if (f_) std::fclose(f_);
}

void JsonlWriter::write(const nlohmann::json& record) {
  // Non-finite doubles would become JSON null silently; dump() does that, which keeps lines parseable.
  const std::string line = record.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace) + "\n";
  KG_CHECK(std::fwrite(line.data(), 1, line.size(), f_) == line.size() && std::fflush(f_) == 0,
           "write error on ", path_);
}

// ---- CRC-32C ----

namespace {

const std::array<uint32_t, 256>& crc_table() {
  static const std::array<uint32_t, 256> table = [] {
    std::array<uint32_t, 256> t{};
    for (uint32_t i = 0; i < 256; ++i) {
      uint32_t c = i;
      for (int k = 0; k < 8; ++k) c = (c & 1) ? (c >> 1) ^ 0x82F63B78u : c >> 1;
      t[i] = c;
    }
    return t;
  }();
  return table;
}

// ---- protobuf encoding (just what Event needs) ----

void put_varint(std::string& s, uint64_t v) {
  while (v >= 0x80) {
    s.push_back(static_cast<char>((v & 0x7f) | 0x80));
    v >>= 7;
  }
  s.push_back(static_cast<char>(v));
}
void put_tag(std::string& s, int field, int wire) {
  put_varint(s, (static_cast<uint64_t>(field) << 3) | wire);
}
void put_fixed64(std::string& s, uint64_t v) {
  for (int i = 0; i < 8; ++i) s.push_back(static_cast<char>(v >> (8 * i)));
}
void put_fixed32(std::string& s, uint32_t v) {
  for (int i = 0; i < 4; ++i) s.push_back(static_cast<char>(v >> (8 * i)));
}
void put_bytes(std::string& s, int field, const std::string& b) {
  put_tag(s, field, 2);
  put_varint(s, b.size());
  s += b;
}

std::string event_header(double wall_time, int64_t step) {
  std::string e;
  uint64_t bits;
  std::memcpy(&bits, &wall_time, 8);
  put_tag(e, 1, 1);
  put_fixed64(e, bits);
  if (step != 0) {  // proto3 default values are omitted
    put_tag(e, 2, 0);
    put_varint(e, static_cast<uint64_t>(step));
  }
  return e;
}

double now_seconds() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

// ---- protobuf decoding ----

struct Reader {
  const std::string& b;
  size_t pos, end;
  const std::string& what;
  uint64_t varint() {
    uint64_t v = 0;
    for (int shift = 0; shift < 64; shift += 7) {
      KG_CHECK(pos < end, what, ": truncated varint");
      const uint8_t c = static_cast<uint8_t>(b[pos++]);
      v |= static_cast<uint64_t>(c & 0x7f) << shift;
      if (!(c & 0x80)) return v;
    }
    KG_FAIL(what, ": varint too long");
  }
  uint64_t fixed(int n) {
    KG_CHECK(pos + n <= end, what, ": truncated fixed field");
    uint64_t v = 0;
    for (int i = 0; i < n; ++i) v |= static_cast<uint64_t>(static_cast<uint8_t>(b[pos + i])) << (8 * i);
    pos += n;
    return v;
  }
  std::pair<size_t, size_t> bytes() {
    const uint64_t n = varint();
    KG_CHECK(n <= end - pos, what, ": length-delimited field runs past its message");
    const size_t s = pos;
    pos += n;
    return {s, s + n};
  }
  void skip(int wire) {
    switch (wire) {
      case 0: varint(); break;
      case 1: fixed(8); break;
      case 2: bytes(); break;
      case 5: fixed(4); break;
      default: KG_FAIL(what, ": unsupported wire type ", wire);
    }
  }
};

}  // namespace

uint32_t crc32c(const void* data, size_t n, uint32_t crc) {
  const auto& t = crc_table();
  const auto* p = static_cast<const uint8_t*>(data);
  crc = ~crc;
  for (size_t i = 0; i < n; ++i) crc = t[(crc ^ p[i]) & 0xff] ^ (crc >> 8);
  return ~crc;
}

uint32_t masked_crc32c(const void* data, size_t n) {
  const uint32_t c = crc32c(data, n);
  return ((c >> 15) | (c << 17)) + 0xa282ead8u;
}

// ---- TensorBoard writer ----

TensorBoardWriter::TensorBoardWriter(const fs::path& log_dir) {
  std::error_code ec;
  fs::create_directories(log_dir, ec);
  KG_CHECK(!ec, "cannot create ", log_dir, ": ", ec.message());
  char host[256] = "localhost";
  ::gethostname(host, sizeof host - 1);
  const double t = now_seconds();
  path_ = log_dir / ("events.out.tfevents." + std::to_string(static_cast<int64_t>(t)) + "." + host);
  f_ = std::fopen(path_.c_str(), "ab");
  KG_CHECK(f_ != nullptr, "cannot open ", path_, " for writing: ", std::strerror(errno));
  std::string e = event_header(t, 0);
  put_bytes(e, 3, "brain.Event:2");
  write_record(e);
}

TensorBoardWriter::~TensorBoardWriter() {
  if (f_) std::fclose(f_);
}

void TensorBoardWriter::write_record(const std::string& data) {
  std::string rec;
  uint64_t len = data.size();
  put_fixed64(rec, len);
  put_fixed32(rec, masked_crc32c(rec.data(), 8));
  rec += data;
  put_fixed32(rec, masked_crc32c(data.data(), data.size()));
  KG_CHECK(std::fwrite(rec.data(), 1, rec.size(), f_) == rec.size() && std::fflush(f_) == 0,
           "write error on ", path_);
}

void TensorBoardWriter::add_scalar(const std::string& tag, double value, int64_t step, double wall_time) {
  add_scalars({{tag, value}}, step, wall_time);
}

void TensorBoardWriter::add_scalars(const std::map<std::string, double>& values, int64_t step,
                                    double wall_time) {
  std::string summary;
  for (const auto& [tag, v] : values) {
    std::string val;
    put_bytes(val, 1, tag);
    const float f = static_cast<float>(v);
    uint32_t bits;
    std::memcpy(&bits, &f, 4);
    put_tag(val, 2, 5);
    put_fixed32(val, bits);
    put_bytes(summary, 1, val);
  }
  std::string e = event_header(wall_time < 0 ? now_seconds() : wall_time, step);
  put_bytes(e, 5, summary);
  write_record(e);
}

std::vector<TfEvent> read_tfevents(const fs::path& path) {
  std::FILE* f = std::fopen(path.c_str(), "rb");
  KG_CHECK(f != nullptr, "cannot open ", path, ": ", std::strerror(errno));
  std::string buf;
  char chunk[65536];
  size_t n;
  while ((n = std::fread(chunk, 1, sizeof chunk, f)) > 0) buf.append(chunk, n);
  std::fclose(f);
  std::vector<TfEvent> out;
  size_t pos = 0;
  for (int64_t idx = 0; pos < buf.size(); ++idx) {
    const std::string what = path.string() + ": record " + std::to_string(idx);
    KG_CHECK(buf.size() - pos >= 12, what, ": truncated header");
    uint64_t len = 0;
    uint32_t len_crc = 0, data_crc = 0;
    std::memcpy(&len, buf.data() + pos, 8);
    std::memcpy(&len_crc, buf.data() + pos + 8, 4);
    KG_CHECK(len_crc == masked_crc32c(buf.data() + pos, 8), what, ": length CRC mismatch");
    KG_CHECK(len <= buf.size() - pos - 12 && buf.size() - pos - 12 - len >= 4, what, ": truncated data");
    const size_t data = pos + 12;
    std::memcpy(&data_crc, buf.data() + data + len, 4);
    KG_CHECK(data_crc == masked_crc32c(buf.data() + data, len), what, ": data CRC mismatch");
    TfEvent ev;
    Reader r{buf, data, data + len, what};
    while (r.pos < r.end) {
      const uint64_t key = r.varint();
      const int field = static_cast<int>(key >> 3), wire = static_cast<int>(key & 7);
      if (field == 1 && wire == 1) {
        const uint64_t bits = r.fixed(8);
        std::memcpy(&ev.wall_time, &bits, 8);
      } else if (field == 2 && wire == 0) {
        ev.step = static_cast<int64_t>(r.varint());
      } else if (field == 3 && wire == 2) {
        auto [s, e] = r.bytes();
        ev.file_version = buf.substr(s, e - s);
      } else if (field == 5 && wire == 2) {
        auto [s, e] = r.bytes();
        Reader sr{buf, s, e, what};
        while (sr.pos < sr.end) {
          const uint64_t k = sr.varint();
          if ((k >> 3) != 1 || (k & 7) != 2) {
            sr.skip(static_cast<int>(k & 7));
            continue;
          }
          auto [vs, ve] = sr.bytes();
          Reader vr{buf, vs, ve, what};
          std::string tag;
          float val = 0;
          while (vr.pos < vr.end) {
            const uint64_t vk = vr.varint();
            if (vk == ((1u << 3) | 2)) {
              auto [ts, te] = vr.bytes();
              tag = buf.substr(ts, te - ts);
            } else if (vk == ((2u << 3) | 5)) {
              const uint32_t bits = static_cast<uint32_t>(vr.fixed(4));
              std::memcpy(&val, &bits, 4);
            } else {
              vr.skip(static_cast<int>(vk & 7));
            }
          }
          ev.scalars.emplace_back(tag, val);
        }
      } else {
        r.skip(wire);
      }
    }
    out.push_back(std::move(ev));
    pos = data + len + 4;
  }
  return out;
}

// ---- progress bar ----

ProgressBar::ProgressBar(int64_t total_steps, std::ostream& out, int tty, int64_t plain_every)
    : total_(total_steps), out_(out), plain_every_(std::max<int64_t>(1, plain_every)) {
  if (tty < 0) {
    const bool is_stdout = &out == &std::cout, is_stderr = &out == &std::cerr;
    tty_ = (is_stdout && ::isatty(1)) || (is_stderr && ::isatty(2));
  } else {
    tty_ = tty != 0;
  }
  clock_ = [] {
    return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
  };
}

std::string ProgressBar::format_duration(double s) {
  if (!std::isfinite(s) || s < 0) return "?";
  const int64_t t = static_cast<int64_t>(std::llround(s));
  std::ostringstream os;
  if (t >= 3600)
    os << t / 3600 << "h" << std::setw(2) << std::setfill('0') << (t % 3600) / 60 << "m" << std::setw(2)
       << t % 60 << "s";
  else if (t >= 60)
    os << t / 60 << "m" << std::setw(2) << std::setfill('0') << t % 60 << "s";
  else
    os << t << "s";
  return os.str();
}

void ProgressBar::update(int64_t step, int64_t epoch,
                         const std::vector<std::pair<std::string, double>>& terms, double lr,
                         double samples_per_s) {
  const double now = clock_();
  if (start_ < 0) {
    start_ = now;
    first_step_ = step;  // rates are measured from the first report on (its own duration is unknown)
  }
  const bool last = step >= total_;
  if (tty_ && !last && now - last_draw_ < 0.1) return;
  if (!tty_ && !last && step % plain_every_ != 0) return;
  last_draw_ = now;
  const int64_t done = step - first_step_;
  const double eta =
      done > 0 ? (now - start_) / static_cast<double>(done) * static_cast<double>(total_ - step) : -1;
  std::ostringstream os;
  os << "epoch " << epoch << " step " << step << "/" << total_;
  if (tty_) {
    const int width = 20;
    const int fill =
        total_ > 0 ? static_cast<int>(width * std::min<double>(1.0, double(step) / double(total_))) : 0;
    os << " [" << std::string(fill, '#') << std::string(width - fill, '.') << "]";
  }
  os << " eta " << (done > 0 ? format_duration(eta) : std::string("?"));
  os << std::setprecision(4);
  for (const auto& [name, v] : terms) os << " " << name << " " << v;
  os << " lr " << std::setprecision(3) << std::scientific << lr << std::defaultfloat;
  os << " " << std::fixed << std::setprecision(1) << samples_per_s << " samples/s" << std::defaultfloat;
  if (tty_) {
    out_ << "\r" << os.str() << "\x1b[K" << std::flush;
    dirty_ = true;
  } else {
    out_ << os.str() << "\n" << std::flush;
  }
}

void ProgressBar::finish() {
  if (tty_ && dirty_) out_ << "\n" << std::flush;
  dirty_ = false;
}

void ProgressBar::note(const std::string& line) {
  if (tty_ && dirty_) out_ << "\r\x1b[K";
  out_ << line << "\n" << std::flush;
  dirty_ = false;
  last_draw_ = -1e300;  // redraw the bar at the next update
}

}  // namespace kg::train
