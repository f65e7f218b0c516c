// Colour / depth / label PNG reading and writing for the YCB-Video layout (OpenImageIO underneath).
// Images are cv::Mat because the rest of the pipeline (hole filling, augmentation) runs OpenCV on them.
//
// Why OpenImageIO and not cv::imread: OIIO reports the file's channel count and bit depth before decoding
// and returns the decoder's own error text for truncated/corrupt files, so errors can say what was wrong;
// cv::imread only returns an empty Mat and silently converts bit depth/channels.
#pragma once

#include <filesystem>

#include <opencv2/core/mat.hpp>

namespace kg::data {

/// Expected image size; a 0 width/height accepts any size.
struct ImageSize {
  int width = 0;
  int height = 0;
};

/// Colour image: CV_8UC3 in **RGB** channel order (not OpenCV's BGR), row-major H×W.
/// Accepts 8-bit RGB or RGBA files (alpha dropped) and 8-bit grey (replicated to 3 channels).
/// Throws kg::Error naming the file when it is missing, unreadable/truncated, not 8-bit, has another channel
/// count, or differs from `expect` in size.
cv::Mat read_color_png(const std::filesystem::path& path, ImageSize expect = {});

/// Depth image: CV_16UC1, raw units (metres = value / factor_depth). Throws kg::Error naming the file when it
/// is missing, unreadable, not single-channel 16-bit, or differs from `expect` in size.
cv::Mat read_depth_png(const std::filesystem::path& path, ImageSize expect = {});

/// Label image: CV_8UC1, 0 = background, 1..21 = class id. Throws kg::Error naming the file when it is
/// missing, unreadable, not single-channel 8-bit, or differs from `expect` in size.
cv::Mat read_label_png(const std::filesystem::path& path, ImageSize expect = {});

/// Writers (atomic: temp file + rename). color: CV_8UC3 RGB; depth: CV_16UC1; label: CV_8UC1.
/// Throw kg::Error naming the file on a wrong Mat type or a write failure.
void write_color_png(const std::filesystem::path& path, const cv::Mat& rgb);
void write_depth_png(const std::filesystem::path& path, const cv::Mat& depth);
void write_label_png(const std::filesystem::path& path, const cv::Mat& label);

}  // namespace kg::data
