// Colour / depth / label PNG reading and writing for the YCB-Video layout (OpenImageIO underneath).
// Images are cv::Mat because the rest of the pipeline (hole filling, augmentation) runs OpenCV on them.
//
// Why OpenImageIO and not cv::imread: OIIO reports the file's channel count and bit depth before decoding
// and returns the decoder's own error text for truncated/corrupt files, so errors can say what was wrong;
// cv::imread only returns an empty Mat and silently converts bit depth/channels.
#pragma once

#include <cstdint>
#include <filesystem>

#include <opencv2/core/mat.hpp>

namespace kg::data {

/// Expected image size; a 0 width/height accepts any size.
struct ImageSize {
  int width = 0;
  int height = 0;
};

/// Largest image the readers accept: a side of at most kMaxImageSide and at most kMaxImagePixels pixels,
/// checked from the file's header before anything is decoded (a small PNG can declare a huge image).
inline constexpr int kMaxImageSide = 16384;
inline constexpr int64_t kMaxImagePixels = int64_t(1) << 26;  // 67 M pixels (8192 x 8192)

/// Every reader below first checks, from the header only, that the file exists, holds PNG data (not, say, a
/// JPEG renamed .png) and is within the size limit above; errors name the file and its role (colour, depth,
/// label).

/// Colour image: CV_8UC3 in **RGB** channel order (not OpenCV's BGR), row-major H×W.
/// Accepts 8-bit RGB or RGBA files (alpha dropped) and 8-bit grey (replicated to 3 channels).
/// Throws kg::Error naming the file when it is missing, unreadable/truncated, not 8-bit, has another channel
/// count, or differs from `expect` in size.
cv::Mat read_color_png(const std::filesystem::path& path, ImageSize expect = {});
/// read_color_png, or with jpeg_ok a JPEG file too (BOP's train_pbr colour images are JPEGs).
cv::Mat read_color_image(const std::filesystem::path& path, ImageSize expect, bool jpeg_ok);

/// Depth image: CV_16UC1, raw units (metres = value / factor_depth). Throws kg::Error naming the file when it
/// is missing, unreadable, not single-channel 16-bit, or differs from `expect` in size.
cv::Mat read_depth_png(const std::filesystem::path& path, ImageSize expect = {});

/// Label image: CV_8UC1, 0 = background, 1..21 = class id. Throws kg::Error naming the file when it is
/// missing, unreadable, not single-channel 8-bit, differs from `expect` in size, or holds a class id above 21
/// (check_label_ids; every reader of label images shares it).
cv::Mat read_label_png(const std::filesystem::path& path, ImageSize expect = {});

/// Throws kg::Error naming `path` when `label` (CV_8UC1) holds an id outside 0..21 (the YCB-Video classes).
/// A mask image (BOP's mask/ and mask_visib/): CV_8UC1 as stored, non-zero = set. Throws kg::Error naming the
/// file as read_label_png does, without the class-id check.
cv::Mat read_mask_png(const std::filesystem::path& path, ImageSize expect = {});

void check_label_ids(const cv::Mat& label, const std::filesystem::path& path);

/// The size in a PNG's header (nothing decoded), after the checks above. `what` names the role ("colour").
ImageSize read_png_size(const std::filesystem::path& path, const char* what);

/// Throws kg::Error naming both files unless the colour and depth PNGs of one frame declare one size (headers
/// only), so that a wrong colour image is not reported as a wrong depth image.
void check_frame_sizes(const std::filesystem::path& color, const std::filesystem::path& depth);

/// Writers (atomic: temp file + rename). color: CV_8UC3 RGB; depth: CV_16UC1; label: CV_8UC1.
/// Throw kg::Error naming the file on a wrong Mat type or a write failure.
void write_color_png(const std::filesystem::path& path, const cv::Mat& rgb);
void write_depth_png(const std::filesystem::path& path, const cv::Mat& depth);
void write_label_png(const std::filesystem::path& path, const cv::Mat& label);

}  // namespace kg::data
