// The YAML training config (yaml-cpp, then the schema and range checks) and a --set override of the same
// text.
#include <string>

#include "core/check.h"
#include "fuzz_input.h"
#include "model/config.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  try {
    const kg::model::Config c = kg::model::parse_config(text, "fuzz.yaml");
    // What a run writes must read back to the same config.
    if (!(kg::model::parse_config(kg::model::config_to_yaml(c), "round trip") == c)) __builtin_trap();
  } catch (const kg::Error&) {
  }
  try {
    kg::model::Config c;
    kg::model::apply_override(c, text);
  } catch (const kg::Error&) {
  }
  return 0;
}
