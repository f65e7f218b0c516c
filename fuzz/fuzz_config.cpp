// The YAML training config (yaml-cpp, then the schema and range checks) and a --set override of the same text.
#include <string>

#include "core/check.h"
#include "fuzz_input.h"
#include "train/config.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  try {
    const kg::train::Config c = kg::train::parse_config(text, "fuzz.yaml");
    // What a run writes must read back to the same config.
    if (!(kg::train::parse_config(kg::train::config_to_yaml(c), "round trip") == c)) __builtin_trap();
  } catch (const kg::Error&) {
  }
  try {
    kg::train::Config c;
    kg::train::apply_override(c, text);
  } catch (const kg::Error&) {
  }
  return 0;
}
