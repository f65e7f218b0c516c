// Model point and keypoint files ("x y z" lines: points.xyz, {class}_8_kps.txt, corners) and the unit check.
#include "core/check.h"
#include "data/object_models.h"
#include "fuzz_input.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const std::filesystem::path path = kg::fuzz::scratch_path("-points.xyz");
  kg::fuzz::write_bytes(path, data, size);
  try {
    const kg::data::Points3 p = kg::data::read_xyz_file(path);
    kg::data::check_model_extent(p, path.string());
  } catch (const kg::Error&) {
  }
  try {
    kg::data::read_xyz_file(path, 8);  // a keypoint file: exactly 8 rows
  } catch (const kg::Error&) {
  }
  return 0;
}
