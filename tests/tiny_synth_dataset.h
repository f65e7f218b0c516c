// The tiny synthetic dataset of the trainer and model-evaluation tests: 3 sequences x 2 frames at 80x64
// (configs/tiny.yaml's size), classes 2, 5 and 13 (13 symmetric), 2 objects a frame; the last sequence is the
// val / keyframe split (2 frames), so train has 4 frames. In the BOP layout: train_pbr/ and test/.
#pragma once

#include <cstdint>
#include <filesystem>

#include "data/synth/dataset_writer.h"

namespace kg::test {

inline void make_tiny_synth_dataset(const std::filesystem::path& out, uint64_t seed,
                                    data::synth::SynthFormat format = data::synth::SynthFormat::Ycb) {
  data::synth::SynthOptions o;
  o.out = out;
  o.format = format;
  o.sequences = 3;
  o.frames = 2;
  o.seed = seed;
  o.width = 80;
  o.height = 64;
  o.classes = {2, 5, 13};
  o.objects_per_frame = 2;
  o.test_sequences = 1;
  o.threads = 2;
  data::synth::generate_dataset(o);
}

}  // namespace kg::test
