// Reliability of the dataset readers (issue 28): image headers checked before decoding (huge sizes, a JPEG
// named .png, a colour image of another size than its depth), ground truth that is not a rotation or not in
// metres, over-long frame ids and a byte-order mark in split lists.
#include <gtest/gtest.h>

#include <cstdint>
#include <fstream>
#include <string>
#include <vector>

#include <OpenImageIO/imageio.h>

#include "core/random.h"
#include "data/image_io.h"
#include "data/object_models.h"
#include "data/ycb_video.h"
#include "test_util.h"
#include "tiny_dataset.h"

namespace kg::data {
namespace {

namespace fs = std::filesystem;
using kg::test::error_message;
using testing::fresh_dir;
using testing::make_tiny_root;

// A path as the readers' messages print it (std::filesystem::path streams quoted).
std::string q(const fs::path& p) { return "\"" + p.string() + "\""; }

// CRC-32 (ISO-HDLC, as PNG chunks use), bitwise.
uint32_t crc32(const std::string& bytes) {
  uint32_t c = 0xFFFFFFFFu;
  for (unsigned char b : bytes) {
    c ^= b;
    for (int k = 0; k < 8; ++k) c = (c >> 1) ^ (0xEDB88320u & (0u - (c & 1u)));
  }
  return c ^ 0xFFFFFFFFu;
}

std::string be32(uint32_t v) {
  return {static_cast<char>(v >> 24), static_cast<char>(v >> 16), static_cast<char>(v >> 8),
          static_cast<char>(v)};
}

std::string chunk(const std::string& type, const std::string& data) {
  return be32(static_cast<uint32_t>(data.size())) + type + data + be32(crc32(type + data));
}

// A PNG whose header declares width x height 8-bit RGB pixels, with a few bytes of image data (a few hundred
// bytes on disk: what a decompression bomb looks like to a reader that decodes first).
void write_png_header_only(const fs::path& path, uint32_t width, uint32_t height) {
  const std::string ihdr = be32(width) + be32(height) + std::string("\x08\x02\x00\x00\x00", 5);
  const std::string png = std::string("\x89PNG\r\n\x1a\n", 8) + chunk("IHDR", ihdr) +
                          chunk("IDAT", std::string("\x78\x9c\x03\x00", 4)) + chunk("IEND", "");
  std::ofstream(path, std::ios::binary) << png;
}

// ---- Silent 9: image headers are checked before anything is decoded ----

TEST(ReliabilityImages, AHugeDeclaredSizeIsRefusedBeforeDecoding) {
  const fs::path dir = fresh_dir("rel_bomb");
  const fs::path p = dir / "big-color.png";
  write_png_header_only(p, 20000, 20000);
  ASSERT_LT(fs::file_size(p), 200u);
  std::string msg = error_message([&] { read_color_png(p); });
  EXPECT_NE(msg.find("colour image " + q(p)), std::string::npos) << msg;
  EXPECT_NE(msg.find("declares 20000x20000 pixels, beyond the limit"), std::string::npos) << msg;
  msg = error_message([&] { read_depth_png(p); });
  EXPECT_NE(msg.find("depth image"), std::string::npos) << msg;
  // A size within the limit passes the header check and fails (here) only at decoding.
  write_png_header_only(p, 64, 48);
  msg = error_message([&] { read_color_png(p); });
  EXPECT_EQ(msg.find("beyond the limit"), std::string::npos) << msg;
  EXPECT_EQ(read_png_size(p, "colour").width, 64);
}

TEST(ReliabilityImages, AJpegNamedPngIsNamedAsSuch) {
  const fs::path dir = fresh_dir("rel_jpeg");
  const fs::path jpg = dir / "x.jpg", png = dir / "000001-color.png";
  {
    auto out = OIIO::ImageOutput::create(jpg.string());
    ASSERT_TRUE(out != nullptr) << "no JPEG writer in OpenImageIO";
    OIIO::ImageSpec spec(16, 8, 3, OIIO::TypeDesc::UINT8);
    ASSERT_TRUE(out->open(jpg.string(), spec));
    std::vector<unsigned char> px(16 * 8 * 3, 100);
    ASSERT_TRUE(out->write_image(OIIO::TypeDesc::UINT8, px.data()));
    ASSERT_TRUE(out->close());
  }
  fs::rename(jpg, png);
  const std::string msg = error_message([&] { read_color_png(png); });
  EXPECT_NE(msg.find("colour image " + q(png) + " is not a PNG file (it holds jpeg"), std::string::npos)
      << msg;
}

TEST(ReliabilityImages, AColourImageOfAnotherSizeIsNamedWithItsDepth) {
  const fs::path root = make_tiny_root("rel_sizes", 1);
  const FramePaths p = frame_paths(root, {1, 1});
  write_color_png(p.color, cv::Mat(24, 32, CV_8UC3, cv::Scalar(1, 2, 3)));  // the depth is 64x48
  const std::string msg = error_message([&] { read_raw_frame(root, {1, 1}, {0, 0}); });
  EXPECT_NE(msg.find("colour image " + q(p.color) + " is 32x24 but the depth image " + q(p.depth) +
                     " of the same frame is 64x48"),
            std::string::npos)
      << msg;
}

// ---- Silent 7: training reads no ground truth that is not a rotation, no model in millimetres ----

TEST(ReliabilityGroundTruth, TrainingFramesRejectScaledRotationsAndMillimetreModels) {
  const fs::path root = make_tiny_root("rel_gt_train", 1);
  const FramePaths p = frame_paths(root, {1, 1});
  YcbMeta meta = read_ycb_meta(p.meta);
  const YcbMeta good = meta;
  meta.poses[0].leftCols<3>() *= 5.0;
  write_ycb_meta(p.meta, meta);
  std::string msg = error_message([&] { read_raw_frame(root, {1, 1}, {0, 0}); });
  EXPECT_NE(msg.find(q(p.meta) + ": pose 0 (class 2) is not a rotation"), std::string::npos) << msg;
  write_ycb_meta(p.meta, good);
  EXPECT_NO_THROW(read_raw_frame(root, {1, 1}, {0, 0}));
  // Model points in millimetres: the dataset refuses the model (training and evaluation), naming the file.
  DatasetOptions opt;
  opt.root = root;
  opt.split = "train";
  opt.image_size = {0, 0};
  opt.num_points = 64;
  const ModelPaths paths{root, {}};
  write_xyz_file(paths.points(5), read_xyz_file(paths.points(5)) * 1000.0);
  const YcbVideoDataset ds(opt);
  msg = error_message([&] { ds.model(5); });
  EXPECT_NE(msg.find("object model " + paths.points(5).string() + " spans"), std::string::npos) << msg;
  EXPECT_NE(msg.find("millimetres"), std::string::npos) << msg;
  EXPECT_NO_THROW(ds.model(2));
  // kgpose_data inspect's dataset reports it as a warning instead (check_model_units off).
  opt.check_model_units = false;
  const YcbVideoDataset lenient(opt);
  EXPECT_NO_THROW(lenient.model(5));
}

TEST(ReliabilityGroundTruth, AHugeLineOfAPointFileIsQuotedCut) {
  const fs::path dir = fresh_dir("rel_xyz");
  std::ofstream(dir / "points.xyz") << "0 0 0\n" << std::string(6 << 20, 'x') << "\n";
  const std::string msg = error_message([&] { read_xyz_file(dir / "points.xyz"); });
  EXPECT_NE(msg.find("points.xyz:2: expected 3 numbers"), std::string::npos) << msg.substr(0, 200);
  EXPECT_NE(msg.find("(6291456 characters)"), std::string::npos) << msg.substr(0, 200);
  EXPECT_LT(msg.size(), 400u);
}

// ---- Silent 12: split lists ----

TEST(ReliabilitySplit, AnOverlongIdIsNamedAndAByteOrderMarkIsSkipped) {
  std::string msg = error_message([] { parse_frame_id("0001/12345678901"); });
  EXPECT_NE(msg.find("12345678901 has 11 digits, at most 9"), std::string::npos) << msg;
  EXPECT_EQ(msg.find("stoi"), std::string::npos) << msg;
  msg = error_message([] { parse_frame_id("12345678901/000001"); });
  EXPECT_NE(msg.find("11 digits"), std::string::npos) << msg;
  const fs::path dir = fresh_dir("rel_bom");
  std::ofstream(dir / "list.txt") << "\xEF\xBB\xBF"
                                     "0001/000001\n0001/000002\n";
  const std::vector<FrameId> ids = read_split_list(dir / "list.txt");
  ASSERT_EQ(ids.size(), 2u);
  EXPECT_EQ(ids[0].sequence, 1);
  EXPECT_EQ(ids[0].frame, 1);
}

}  // namespace
}  // namespace kg::data
