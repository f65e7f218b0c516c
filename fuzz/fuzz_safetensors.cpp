// safetensors (model.safetensors, optimizer.safetensors of a checkpoint; pretrained weights).
#include <string>

#include "core/check.h"
#include "core/serialize.h"
#include "fuzz_input.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  try {
    kg::MetadataMap meta;
    kg::parse_safetensors(std::string(reinterpret_cast<const char*>(data), size), "fuzz.safetensors", &meta);
  } catch (const kg::Error&) {
  }
  return 0;
}
