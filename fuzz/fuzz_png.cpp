// The PNG readers of the colour, depth and label images (header check first, then the decode) and the
// label-id check shared by the data tools.
#include "core/check.h"
#include "data/image_io.h"
#include "fuzz_input.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const std::filesystem::path path = kg::fuzz::scratch_path("-color.png");
  kg::fuzz::write_bytes(path, data, size);
  try {
    kg::data::read_png_size(path, "image");
  } catch (const kg::Error&) {
  }
  try {
    kg::data::read_color_png(path);
  } catch (const kg::Error&) {
  }
  try {
    kg::data::read_depth_png(path);
  } catch (const kg::Error&) {
  }
  try {
    const cv::Mat label = kg::data::read_label_png(path);
    kg::data::check_label_ids(label, path);
  } catch (const kg::Error&) {
  }
  return 0;
}
