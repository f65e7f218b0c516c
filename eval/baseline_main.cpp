// kgpose_baseline: writes the centroid baseline's predictions as a BOP results CSV (score it with
// kgpose_eval).
#include <CLI/CLI.hpp>

#include <iostream>

#include "core/check.h"
#include "eval/baseline.h"

int main(int argc, char** argv) {
  CLI::App app{
      "kgpose_baseline: the trivial reference method (translation = centroid of the object's depth pixels "
      "under the\n"
      "ground-truth label image, rotation = identity), written as a BOP results CSV for kgpose_eval "
      "--predictions."};
  std::string dataset, split = "keyframe", out;
  app.add_option("--dataset", dataset, "YCB-Video-layout root")->required();
  app.add_option("--split", split, "keyframe | test | NAME | PATH")->capture_default_str();
  app.add_option("--out", out, "predictions CSV to write")->required();
  kg::eval::IcpOptions icp;
  app.add_option("--icp", icp.iterations,
                 "ICP iterations refining each pose on its segment's pixels (0: none)")
      ->check(CLI::Range(0, 1000))
      ->capture_default_str();
  app.add_option("--icp-max-distance", icp.max_distance, "metres: ICP pairs farther apart are never inliers")
      ->check(CLI::Range(0.004, 1.0))
      ->capture_default_str();
  CLI11_PARSE(app, argc, argv);
  try {
    const auto rows = kg::eval::centroid_baseline(dataset, split, icp);
    kg::eval::write_bop_csv(out, rows);
    std::cout << "kgpose_baseline: " << rows.size() << " predictions written to " << out << "\n";
  } catch (const std::exception& e) {
    std::cerr << "kgpose_baseline: error: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
