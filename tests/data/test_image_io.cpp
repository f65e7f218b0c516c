// PNG reading/writing: round trips, RGBA, and the size / bit-depth / truncation / missing-file messages.
#include <fstream>

#include <OpenImageIO/imageio.h>
#include <gtest/gtest.h>

#include "core/check.h"
#include "data/image_io.h"
#include "tiny_dataset.h"

#include "test_util.h"

namespace kg::data {
namespace {

namespace fs = std::filesystem;
using testing::fresh_dir;

using kg::test::error_message;

void write_oiio(const fs::path& p, int w, int h, int nch, OIIO::TypeDesc t, const void* data) {
  auto out = OIIO::ImageOutput::create(p.string());
  ASSERT_TRUE(out);
  ASSERT_TRUE(out->open(p.string(), OIIO::ImageSpec(w, h, nch, t)));
  ASSERT_TRUE(out->write_image(t, data));
  out->close();
}

TEST(ImageIo, RoundTripsColourDepthLabel) {
  const auto dir = fresh_dir("img");
  cv::Mat rgb(5, 7, CV_8UC3), d(5, 7, CV_16UC1), l(5, 7, CV_8UC1);
  cv::randu(rgb, 0, 255);
  cv::randu(d, 0, 65535);
  cv::randu(l, 0, 21);
  write_color_png(dir / "c.png", rgb);
  write_depth_png(dir / "d.png", d);
  write_label_png(dir / "l.png", l);
  EXPECT_EQ(cv::norm(read_color_png(dir / "c.png", {7, 5}), rgb, cv::NORM_INF), 0);
  EXPECT_EQ(cv::norm(read_depth_png(dir / "d.png", {7, 5}), d, cv::NORM_INF), 0);
  EXPECT_EQ(cv::norm(read_label_png(dir / "l.png"), l, cv::NORM_INF), 0);
  // Channel order is RGB in memory and in the file (not OpenCV's BGR).
  auto in = OIIO::ImageInput::open((dir / "c.png").string());
  std::vector<uint8_t> px(5 * 7 * 3);
  in->read_image(0, 0, 0, 3, OIIO::TypeDesc::UINT8, px.data());
  EXPECT_EQ(px[0], rgb.at<cv::Vec3b>(0, 0)[0]);
  EXPECT_EQ(px[2], rgb.at<cv::Vec3b>(0, 0)[2]);
  // No temporary file is left behind by the atomic writer.
  int n = 0;
  for (auto& e : fs::directory_iterator(dir)) n += e.is_regular_file();
  EXPECT_EQ(n, 3);
}

TEST(ImageIo, RgbaColourDropsAlpha) {
  const auto dir = fresh_dir("img");
  std::vector<uint8_t> rgba = {10, 20, 30, 255, 40, 50, 60, 0};
  write_oiio(dir / "rgba.png", 2, 1, 4, OIIO::TypeDesc::UINT8, rgba.data());
  const cv::Mat c = read_color_png(dir / "rgba.png");
  ASSERT_EQ(c.type(), CV_8UC3);
  EXPECT_EQ(c.at<cv::Vec3b>(0, 1), cv::Vec3b(40, 50, 60));
  EXPECT_EQ(c.at<cv::Vec3b>(0, 0), cv::Vec3b(10, 20, 30));
}

TEST(ImageIoBadInput, WrongSize) {
  const auto dir = fresh_dir("img");
  write_depth_png(dir / "d.png", cv::Mat(4, 6, CV_16UC1, cv::Scalar(5)));
  const std::string e = error_message([&] { read_depth_png(dir / "d.png", {640, 480}); });
  EXPECT_NE(e.find("d.png"), std::string::npos) << e;
  EXPECT_NE(e.find("is 6x4, expected 640x480"), std::string::npos) << e;
}

TEST(ImageIoBadInput, WrongBitDepthOrChannels) {
  const auto dir = fresh_dir("img");
  write_label_png(dir / "eight.png", cv::Mat(4, 6, CV_8UC1, cv::Scalar(1)));
  std::string e = error_message([&] { read_depth_png(dir / "eight.png"); });
  EXPECT_NE(e.find("is 8-bit with 1 channel(s), expected 16-bit single-channel"), std::string::npos) << e;
  write_depth_png(dir / "sixteen.png", cv::Mat(4, 6, CV_16UC1, cv::Scalar(1)));
  e = error_message([&] { read_label_png(dir / "sixteen.png"); });
  EXPECT_NE(e.find("label image"), std::string::npos) << e;
  EXPECT_NE(e.find("expected 8-bit single-channel"), std::string::npos) << e;
  e = error_message([&] { read_color_png(dir / "sixteen.png"); });
  EXPECT_NE(e.find("is 16-bit, expected 8-bit RGB"), std::string::npos) << e;
  write_color_png(dir / "rgb.png", cv::Mat(4, 6, CV_8UC3, cv::Scalar(1, 2, 3)));
  e = error_message([&] { read_label_png(dir / "rgb.png"); });
  EXPECT_NE(e.find("with 3 channel(s)"), std::string::npos) << e;
}

TEST(ImageIoBadInput, TruncatedAndMissing) {
  const auto dir = fresh_dir("img");
  cv::Mat d(48, 64, CV_16UC1);
  cv::randu(d, 0, 65535);  // noise does not compress: truncation hits pixel data
  write_depth_png(dir / "t.png", d);
  fs::resize_file(dir / "t.png", fs::file_size(dir / "t.png") / 2);
  std::string e = error_message([&] { read_depth_png(dir / "t.png"); });
  EXPECT_NE(e.find("t.png"), std::string::npos) << e;
  EXPECT_NE(e.find("depth image"), std::string::npos) << e;
  e = error_message([&] { read_color_png(dir / "none.png"); });
  EXPECT_NE(e.find("missing colour image"), std::string::npos) << e;
  { std::ofstream(dir / "junk.png") << "not a png"; }
  e = error_message([&] { read_label_png(dir / "junk.png"); });
  EXPECT_NE(e.find("label image"), std::string::npos) << e;
  EXPECT_NE(e.find("is not a PNG file (it holds unknown data"), std::string::npos) << e;
  // No PNG signature: refused before OpenImageIO probes every reader it has on it (found by fuzzing: 0.7 s
  // and 140 MB for these 86 bytes).
  e = error_message(
      [&] { read_color_png(fs::path(KG_FIXTURE_DIR) / "fuzz/png/bad_signature_slow_probe.png"); });
  EXPECT_NE(e.find("is not a PNG file"), std::string::npos) << e;
  // A PNG signature with nothing after it still reaches the decoder, which names the file.
  {
    std::ofstream f(dir / "sig.png", std::ios::binary);
    f << "\x89PNG\r\n\x1a\n";
  }
  e = error_message([&] { read_label_png(dir / "sig.png"); });
  EXPECT_NE(e.find("cannot read label image"), std::string::npos) << e;
}

TEST(ImageIoBadInput, WriterRejectsWrongType) {
  const auto dir = fresh_dir("img");
  const std::string e = error_message([&] { write_depth_png(dir / "x.png", cv::Mat(2, 2, CV_8UC1)); });
  EXPECT_NE(e.find("expected CV_16UC1"), std::string::npos) << e;
  EXPECT_FALSE(fs::exists(dir / "x.png"));
}

}  // namespace
}  // namespace kg::data
