// kgpose_baseline: writes the centroid baseline's predictions as a BOP results CSV (score it with kgpose_eval).
#include <CLI/CLI.hpp>

#include <iostream>

#include "core/check.h"
#include "eval/baseline.h"

int main(int argc, char** argv) {
  CLI::App app{
      "kgpose_baseline: the trivial reference method (translation = centroid of the object's depth pixels under the\n"
      "ground-truth label image, rotation = identity), written as a BOP results CSV for kgpose_eval --predictions."};
  std::string dataset, split = "keyframe", out;
  app.add_option("--dataset", dataset, "YCB-Video-layout root")->required();
  app.add_option("--split", split, "keyframe | test | NAME | PATH")->capture_default_str();
  app.add_option("--out", out, "predictions CSV to write")->required();
  CLI11_PARSE(app, argc, argv);
  try {
    const auto rows = kg::eval::centroid_baseline(dataset, split);
    kg::eval::write_bop_csv(out, rows);
    std::cout << "kgpose_baseline: " << rows.size() << " predictions written to " << out << "\n";
  } catch (const std::exception& e) {
    std::cerr << "kgpose_baseline: error: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
