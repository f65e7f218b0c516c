// safetensors: round trip of every dtype and of non-contiguous tensors, metadata, and each bad-file error.
#include "core/serialize.h"

#include <gtest/gtest.h>

#include <cstring>
#include <filesystem>
#include <fstream>

#include "core/ops.h"
#include "test_util.h"

namespace kg {
namespace {

namespace fs = std::filesystem;

using test::error_message;

TEST(Serialize, RoundTripAllDtypesAndMetadata) {
  Generator g(1);
  TensorMap m;
  m["w"] = randn({3, 4}, g);
  m["wt"] = randn({4, 3}, g).transpose(0, 1);  // stored contiguous
  m["d"] = randn({2}, g, 0, 1, DType::f64);
  m["idx"] = arange(5);
  m["i32"] = arange(3).to(DType::i32);
  m["u8"] = arange(4).to(DType::u8);
  m["flag"] = gt(arange(3), scalar_tensor(0, DType::i64));
  m["scalar"] = scalar_tensor(7.5);
  test::TempDir dir("serialize");
  const fs::path p = dir.path / "a.safetensors";
  save_safetensors(p, m, {{"format", "pt"}, {"step", "12"}});
  MetadataMap meta;
  TensorMap r = load_safetensors(p, &meta);
  ASSERT_EQ(r.size(), m.size());
  for (const auto& [k, t] : m) {
    ASSERT_TRUE(r.count(k)) << k;
    EXPECT_EQ(r[k].dtype(), t.dtype()) << k;
    EXPECT_EQ(r[k].shape(), t.shape()) << k;
    EXPECT_TRUE(test::all_close(r[k], t, 0, 0)) << k;
  }
  EXPECT_EQ(meta["step"], "12");
  // The data section starts 8-byte aligned.
  std::ifstream f(p, std::ios::binary);
  uint64_t hlen = 0;
  f.read(reinterpret_cast<char*>(&hlen), 8);
  EXPECT_EQ(hlen % 8, 0u);
}

TEST(Serialize, TruncatedFile) {
  const std::string bytes = safetensors_bytes({{"x", ones({100})}});
  EXPECT_NE(error_message([&] {
              parse_safetensors(bytes.substr(0, bytes.size() - 4), "t.st");
            }).find("outside the data section"),
            std::string::npos);
  EXPECT_NE(error_message([&] { parse_safetensors(bytes.substr(0, 5), "t.st"); }).find("truncated"),
            std::string::npos);
  EXPECT_NE(
      error_message([&] { parse_safetensors(bytes.substr(0, 20), "t.st"); }).find("exceeds the file size"),
      std::string::npos);
}

std::string with_header(const std::string& json, size_t data_bytes) {
  std::string out(8, '\0');
  const uint64_t n = json.size();
  std::memcpy(out.data(), &n, 8);
  return out + json + std::string(data_bytes, '\0');
}

TEST(Serialize, BadHeaderDtypeAndShape) {
  EXPECT_NE(
      error_message([] { parse_safetensors(with_header("{not json", 0), "h.st"); }).find("not valid JSON"),
      std::string::npos);
  EXPECT_NE(error_message([] {
              parse_safetensors(with_header(R"({"x":{"dtype":"F16","shape":[2],"data_offsets":[0,4]}})", 4),
                                "h.st");
            }).find("unsupported dtype"),
            std::string::npos);
  const std::string msg = error_message([] {
    parse_safetensors(with_header(R"({"x":{"dtype":"F32","shape":[3],"data_offsets":[0,8]}})", 8), "h.st");
  });
  EXPECT_NE(msg.find("'x'"), std::string::npos);
  EXPECT_NE(msg.find("needs 12"), std::string::npos);
  EXPECT_NE(error_message([] {
              load_safetensors("/nonexistent/file.safetensors");
            }).find("/nonexistent/file.safetensors"),
            std::string::npos);
}

}  // namespace
}  // namespace kg
