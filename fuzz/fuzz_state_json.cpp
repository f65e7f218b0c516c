// A checkpoint's state.json (verify_checkpoint, load_checkpoint). An input that is a JSON object is applied
// as a merge patch to the state.json of a valid checkpoint (so field types and ranges are reached); any other
// input replaces state.json as it is.
#include <fstream>
#include <sstream>
#include <string>

#include <nlohmann/json.hpp>

#include "core/check.h"
#include "core/tensor.h"
#include "fuzz_input.h"
#include "model/checkpoint.h"

namespace {

struct Scratch {
  std::filesystem::path dir;
  nlohmann::json base;
};

const Scratch& scratch() {
  static const Scratch s = [] {
    Scratch r;
    r.dir = kg::fuzz::scratch_path("-checkpoints") / "step-000000010";
    std::filesystem::remove_all(r.dir.parent_path());
    std::filesystem::create_directories(r.dir.parent_path());
    kg::model::Checkpoint ck;
    ck.model["w"] = kg::full({2, 3}, 0.5f);
    ck.optimizer["m"] = kg::full({4}, 0.25f);
    ck.state.step = 10;
    ck.state.epoch = 1;
    kg::model::save_checkpoint(r.dir, ck);
    std::ifstream f(r.dir / "state.json");
    std::stringstream text;
    text << f.rdbuf();
    r.base = nlohmann::json::parse(text.str());
    return r;
  }();
  return s;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const Scratch& s = scratch();
  const std::string input(reinterpret_cast<const char*>(data), size);
  const nlohmann::json patch = nlohmann::json::parse(input, nullptr, false);
  std::string text = input;
  if (!patch.is_discarded() && patch.is_object()) {
    nlohmann::json state = s.base;
    state.merge_patch(patch);
    text = state.dump();
  }
  kg::fuzz::write_bytes(s.dir / "state.json", reinterpret_cast<const uint8_t*>(text.data()), text.size());
  try {
    kg::model::verify_checkpoint(s.dir);
  } catch (const kg::Error&) {
  }
  try {
    kg::model::load_checkpoint(s.dir);
  } catch (const kg::Error&) {
  }
  return 0;
}
