// PNG reading/writing through OpenImageIO into cv::Mat buffers, with checks on size, channels and bit depth.
#include "data/image_io.h"

#include <cstring>
#include <fstream>
#include <string>

#include <OpenImageIO/imageio.h>
#include <opencv2/core.hpp>

#include "core/check.h"
#include "data/atomic_file.h"
#include "data/ycb_classes.h"

namespace kg::data {

namespace fs = std::filesystem;

namespace {

std::string bits_name(const OIIO::TypeDesc& t) {
  if (t == OIIO::TypeDesc::UINT8) return "8-bit";
  if (t == OIIO::TypeDesc::UINT16) return "16-bit";
  return std::string(t.c_str());
}

// OIIO error texts may span lines; keep messages on one line.
std::string one_line(std::string s) {
  while (!s.empty() && s.back() == '\n') s.pop_back();
  for (auto& c : s)
    if (c == '\n') c = ';';
  return s;
}

// The format a file's first bytes announce: "png" for the PNG signature, else a few common image formats by
// their magic numbers, "unknown" otherwise. Checked before OpenImageIO opens the file: given anything but a
// PNG, OIIO tries every reader it has on the content (0.7 s and 140 MB for an 86-byte damaged file, found by
// fuzzing).
std::string sniff_format(const fs::path& path) {
  unsigned char b[8] = {};
  std::ifstream f(path, std::ios::binary);
  f.read(reinterpret_cast<char*>(b), sizeof b);
  const auto n = f.gcount();
  static const unsigned char kPng[8] = {0x89, 'P', 'N', 'G', 0x0d, 0x0a, 0x1a, 0x0a};
  if (n == 8 && std::memcmp(b, kPng, 8) == 0) return "png";
  if (n >= 3 && b[0] == 0xff && b[1] == 0xd8 && b[2] == 0xff) return "jpeg";
  if (n >= 4 && ((b[0] == 'I' && b[1] == 'I' && b[2] == 42 && b[3] == 0) ||
                 (b[0] == 'M' && b[1] == 'M' && b[2] == 0 && b[3] == 42)))
    return "tiff";
  if (n >= 4 && std::memcmp(b, "GIF8", 4) == 0) return "gif";
  if (n >= 2 && b[0] == 'B' && b[1] == 'M') return "bmp";
  return n == 0 ? "no" : "unknown";
}

// Opens the file and checks its size; returns the input with its spec. `what` names the image role.
// jpeg_ok: a JPEG file is accepted too (BOP's colour images may be either).
std::unique_ptr<OIIO::ImageInput> open_checked(const fs::path& path, const char* what, ImageSize expect,
                                               bool jpeg_ok = false) {
  KG_CHECK(fs::exists(path), "missing ", what, " image ", path);
  const std::string sniffed = sniff_format(path);
  KG_CHECK(sniffed == "png" || (jpeg_ok && sniffed == "jpeg"), what, " image ", path, " is not a PNG",
           jpeg_ok ? " or JPEG" : "", " file (it holds ", sniffed, " data: no ",
           jpeg_ok ? "PNG or JPEG" : "PNG", " signature)");
  // Unassociated alpha: by default OIIO premultiplies RGBA PNGs, which would darken (or zero) colour where
  // alpha < 255; we drop alpha and want the stored RGB.
  OIIO::ImageSpec config;
  config.attribute("oiio:UnassociatedAlpha", 1);
  auto in = OIIO::ImageInput::open(path.string(), &config);
  if (!in) {
    const std::string err = one_line(OIIO::geterror());
    KG_FAIL("cannot read ", what, " image ", path, ": ", err.empty() ? "unknown format" : err);
  }
  // OIIO picks a reader by content when the extension's fails: a JPEG named .png would decode.
  const std::string format = in->format_name();
  KG_CHECK(format == "png" || (jpeg_ok && format == "jpeg"), what, " image ", path, " is not a PNG",
           jpeg_ok ? " or JPEG" : "", " file (it holds ", format, " data)");
  const auto& spec = in->spec();
  KG_CHECK(spec.width >= 1 && spec.height >= 1 && spec.width <= kMaxImageSide &&
               spec.height <= kMaxImageSide && int64_t(spec.width) * spec.height <= kMaxImagePixels,
           what, " image ", path, " declares ", spec.width, "x", spec.height, " pixels, beyond the limit of ",
           kMaxImageSide, " per side and ", kMaxImagePixels, " in all (not decoded)");
  if (expect.width > 0 && expect.height > 0)
    KG_CHECK(spec.width == expect.width && spec.height == expect.height, what, " image ", path, " is ",
             spec.width, "x", spec.height, ", expected ", expect.width, "x", expect.height);
  return in;
}

void read_pixels(OIIO::ImageInput& in, const fs::path& path, const char* what, int nch, OIIO::TypeDesc type,
                 cv::Mat& out) {
  if (!in.read_image(0, 0, 0, nch, type, out.data)) {
    const std::string err = one_line(in.geterror());
    KG_FAIL("cannot decode ", what, " image ", path, " (truncated or corrupt?): ", err);
  }
}

void write_png(const fs::path& path, const cv::Mat& img, int nch, OIIO::TypeDesc type) {
  write_atomically(path, [&](const fs::path& tmp) {
    auto out = OIIO::ImageOutput::create(tmp.string());
    KG_CHECK(out != nullptr, "cannot create PNG writer for ", tmp, ": ", OIIO::geterror());
    OIIO::ImageSpec spec(img.cols, img.rows, nch, type);
    KG_CHECK(out->open(tmp.string(), spec), "cannot open ", tmp, " for writing: ", out->geterror());
    const cv::Mat c = img.isContinuous() ? img : img.clone();
    KG_CHECK(out->write_image(type, c.data), "cannot write ", tmp, ": ", out->geterror());
    KG_CHECK(out->close(), "cannot close ", tmp, ": ", out->geterror());
  });
}

}  // namespace

cv::Mat read_color_png(const fs::path& path, ImageSize expect) {
  return read_color_image(path, expect, false);
}

cv::Mat read_color_image(const fs::path& path, ImageSize expect, bool jpeg_ok) {
  auto in = open_checked(path, "colour", expect, jpeg_ok);
  const auto& spec = in->spec();
  KG_CHECK(spec.format == OIIO::TypeDesc::UINT8, "colour image ", path, " is ", bits_name(spec.format),
           ", expected 8-bit RGB or RGBA");
  KG_CHECK(spec.nchannels == 1 || spec.nchannels == 3 || spec.nchannels == 4, "colour image ", path, " has ",
           spec.nchannels, " channels, expected 3 (RGB) or 4 (RGBA)");
  cv::Mat rgb(spec.height, spec.width, CV_8UC3);
  if (spec.nchannels == 1) {
    cv::Mat grey(spec.height, spec.width, CV_8UC1);
    read_pixels(*in, path, "colour", 1, OIIO::TypeDesc::UINT8, grey);
    cv::Mat planes[] = {grey, grey, grey};
    cv::merge(planes, 3, rgb);
  } else {
    // Channels [0, 3) only: RGBA files lose their alpha here, as FFB6D keeps the first 3 channels.
    read_pixels(*in, path, "colour", 3, OIIO::TypeDesc::UINT8, rgb);
  }
  return rgb;
}

cv::Mat read_depth_png(const fs::path& path, ImageSize expect) {
  auto in = open_checked(path, "depth", expect);
  const auto& spec = in->spec();
  KG_CHECK(spec.nchannels == 1 && spec.format == OIIO::TypeDesc::UINT16, "depth image ", path, " is ",
           bits_name(spec.format), " with ", spec.nchannels, " channel(s), expected 16-bit single-channel");
  cv::Mat d(spec.height, spec.width, CV_16UC1);
  read_pixels(*in, path, "depth", 1, OIIO::TypeDesc::UINT16, d);
  return d;
}

namespace {

// An 8-bit single-channel image as stored; `what` names its role in errors.
cv::Mat read_u8_single(const fs::path& path, const char* what, ImageSize expect) {
  auto in = open_checked(path, what, expect);
  const auto& spec = in->spec();
  KG_CHECK(spec.nchannels == 1 && spec.format == OIIO::TypeDesc::UINT8, what, " image ", path, " is ",
           bits_name(spec.format), " with ", spec.nchannels, " channel(s), expected 8-bit single-channel");
  cv::Mat m(spec.height, spec.width, CV_8UC1);
  read_pixels(*in, path, what, 1, OIIO::TypeDesc::UINT8, m);
  return m;
}

}  // namespace

cv::Mat read_label_png(const fs::path& path, ImageSize expect) {
  cv::Mat l = read_u8_single(path, "label", expect);
  check_label_ids(l, path);
  return l;
}

cv::Mat read_mask_png(const fs::path& path, ImageSize expect) { return read_u8_single(path, "mask", expect); }

void check_label_ids(const cv::Mat& label, const fs::path& path) {
  KG_CHECK(label.type() == CV_8UC1, "label image ", path, ": expected 8-bit single-channel ids");
  double max_label = 0;
  cv::minMaxLoc(label, nullptr, &max_label);
  KG_CHECK(max_label <= kNumYcbObjects, "label image ", path, " holds class id ", max_label, ", expected 0..",
           kNumYcbObjects);
}

ImageSize read_png_size(const fs::path& path, const char* what) {
  auto in = open_checked(path, what, {});
  return {in->spec().width, in->spec().height};
}

void check_frame_sizes(const fs::path& color, const fs::path& depth) {
  const ImageSize c = read_png_size(color, "colour"), d = read_png_size(depth, "depth");
  KG_CHECK(c.width == d.width && c.height == d.height, "colour image ", color, " is ", c.width, "x", c.height,
           " but the depth image ", depth, " of the same frame is ", d.width, "x", d.height,
           ": the two must have one size");
}

void write_color_png(const fs::path& path, const cv::Mat& rgb) {
  KG_CHECK(rgb.type() == CV_8UC3, "write_color_png ", path, ": expected CV_8UC3 RGB, got type ", rgb.type());
  write_png(path, rgb, 3, OIIO::TypeDesc::UINT8);
}

void write_depth_png(const fs::path& path, const cv::Mat& depth) {
  KG_CHECK(depth.type() == CV_16UC1, "write_depth_png ", path, ": expected CV_16UC1, got type ",
           depth.type());
  write_png(path, depth, 1, OIIO::TypeDesc::UINT16);
}

void write_label_png(const fs::path& path, const cv::Mat& label) {
  KG_CHECK(label.type() == CV_8UC1, "write_label_png ", path, ": expected CV_8UC1, got type ", label.type());
  write_png(path, label, 1, OIIO::TypeDesc::UINT8);
}

}  // namespace kg::data
