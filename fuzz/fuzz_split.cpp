// Split lists (image_sets/*.txt, FFB6D's test_data_list.txt), frame ids and -box.txt files.
#include <string>

#include "core/check.h"
#include "data/ycb_split.h"
#include "fuzz_input.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const std::filesystem::path path = kg::fuzz::scratch_path("-list.txt");
  kg::fuzz::write_bytes(path, data, size);
  try {
    kg::data::read_split_list(path);
  } catch (const kg::Error&) {
  }
  try {
    kg::data::read_box_file(path);
  } catch (const kg::Error&) {
  }
  try {
    kg::data::parse_frame_id(std::string(reinterpret_cast<const char*>(data), size));
  } catch (const kg::Error&) {
  }
  return 0;
}
