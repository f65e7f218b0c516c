// BOP results CSV (scene_id,im_id,obj_id,score,R,t,time).
#include <string_view>

#include "core/check.h"
#include "eval/bop_csv.h"
#include "fuzz_input.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  try {
    kg::eval::parse_bop_csv(std::string_view(reinterpret_cast<const char*>(data), size), "fuzz.csv");
  } catch (const kg::Error&) {
  }
  return 0;
}
