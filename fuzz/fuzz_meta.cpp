// -meta.mat (MATLAB v5 / v7.3 via libmatio): read_ycb_meta and the pose checks of training and evaluation.
#include "core/check.h"
#include "data/ycb_meta.h"
#include "fuzz_input.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const std::filesystem::path path = kg::fuzz::scratch_path("-meta.mat");
  kg::fuzz::write_bytes(path, data, size);
  try {
    const kg::data::YcbMeta meta = kg::data::read_ycb_meta(path);
    kg::data::check_meta_poses(meta, path);
  } catch (const kg::Error&) {
  }
  return 0;
}
