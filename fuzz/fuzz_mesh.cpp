// Object meshes (textured.obj through assimp).
#include "core/check.h"
#include "data/object_models.h"
#include "fuzz_input.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const std::filesystem::path path = kg::fuzz::scratch_path("-textured.obj");
  kg::fuzz::write_bytes(path, data, size);
  try {
    kg::data::read_mesh(path);
  } catch (const kg::Error&) {
  }
  return 0;
}
