// Bad input: broken mesh files, badly named mesh folders and bad command-line flags give clear errors.
#include <gtest/gtest.h>

#include <fstream>

#include "core/check.h"

#include "data/synth/dataset_writer.h"
#include "data/synth/mesh_io.h"
#include "data/synth/ycb_objects.h"
#include "data/ycb_split.h"
#include "synth_test_util.h"

namespace {

namespace fs = std::filesystem;
using namespace kg::data::synth;
using kg::synth_test::fresh_dir;
using kg::synth_test::run_program;

std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const kg::Error& e) {
    return e.what();
  }
  return "";
}

void write(const fs::path& p, const std::string& text) { std::ofstream(p) << text; }

TEST(SynthErrors, BadMeshFilesNameTheFile) {
  const fs::path dir = fresh_dir("badmesh");
  EXPECT_NE(error_of([&] { load_user_mesh(dir / "missing.obj", 1.0, 0); }).find("missing.obj"),
            std::string::npos);
  write(dir / "garbage.ply", "this is not a ply file\n\x01\x02\x03");
  const std::string g = error_of([&] { load_user_mesh(dir / "garbage.ply", 1.0, 0); });
  EXPECT_NE(g.find("garbage.ply"), std::string::npos) << g;
  write(dir / "points_only.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\n");
  const std::string p = error_of([&] { load_user_mesh(dir / "points_only.obj", 1.0, 0); });
  EXPECT_NE(p.find("points_only.obj"), std::string::npos) << p;
  // A millimetre mesh read as metres: the message says which scale to use.
  write(dir / "mm.obj", "v 0 0 0\nv 100 0 0\nv 0 100 0\nf 1 2 3\n");
  const std::string mm = error_of([&] { load_user_mesh(dir / "mm.obj", 1.0, 0); });
  EXPECT_NE(mm.find("--mesh-scale 0.001"), std::string::npos) << mm;
  EXPECT_NO_THROW(load_user_mesh(dir / "mm.obj", 0.001, 0));
  EXPECT_NE(error_of([&] { load_user_mesh(dir / "mm.obj", -1.0, 0); }).find("scale"), std::string::npos);
}

TEST(SynthErrors, MeshFolderEntriesMustBeNamedByClass) {
  const fs::path dir = fresh_dir("names");
  write(dir / "teapot.obj", "v 0 0 0\nv 0.1 0 0\nv 0 0.1 0\nf 1 2 3\n");
  const std::string e = error_of([&] { find_user_meshes(dir); });
  EXPECT_NE(e.find("teapot.obj"), std::string::npos) << e;
  EXPECT_NE(e.find("YCB class"), std::string::npos) << e;
  fs::remove(dir / "teapot.obj");
  write(dir / "14.obj", "v 0 0 0\nv 0.1 0 0\nv 0 0.1 0\nf 1 2 3\n");
  write(dir / "025_mug.ply", "ply\n");
  const std::string twice = error_of([&] { find_user_meshes(dir); });
  EXPECT_NE(twice.find("two meshes"), std::string::npos) << twice;
  fs::remove(dir / "025_mug.ply");
  const auto found = find_user_meshes(dir);
  EXPECT_EQ(found[13], dir / "14.obj");
  // A broken mesh stops generation with its name.
  write(dir / "14.obj", "garbage");
  SynthOptions o;
  o.out = fresh_dir("names_out");
  o.mesh_dir = dir;
  o.sequences = 1;
  o.frames = 1;
  const std::string gen = error_of([&] { generate_dataset(o); });
  EXPECT_NE(gen.find("14.obj"), std::string::npos) << gen;
}

TEST(SynthErrors, OptionValidationNamesTheFlag) {
  SynthOptions o;
  o.out = "/tmp/unused";
  auto check = [&](const std::function<void(SynthOptions&)>& bad, const std::string& flag) {
    SynthOptions b = o;
    bad(b);
    const std::string e = error_of([&] { validate_options(b); });
    EXPECT_NE(e.find(flag), std::string::npos) << "for " << flag << ": '" << e << "'";
  };
  check([](SynthOptions& b) { b.sequences = 0; }, "--sequences");
  check([](SynthOptions& b) { b.frames = -2; }, "--frames");
  check([](SynthOptions& b) { b.width = 8; }, "--width");
  check([](SynthOptions& b) { b.classes = {3, 22}; }, "--classes");
  check([](SynthOptions& b) { b.classes = {3, 3}; }, "--classes");
  check([](SynthOptions& b) { b.test_sequences = 9; }, "--test-sequences");
  check([](SynthOptions& b) { b.val_sequences = -1; }, "--val-sequences");
  check([](SynthOptions& b) { b.val_sequences = b.sequences; }, "--val-sequences");
  check([](SynthOptions& b) { b.mesh_dir = "/nonexistent/meshes"; }, "--mesh-dir");
  check([](SynthOptions& b) { b.out.clear(); }, "--out");
  check([](SynthOptions& b) { b.threads = 100000; }, "--threads");
  check([](SynthOptions& b) { b.min_distance = 0.0; }, "--min-distance");
  check([](SynthOptions& b) { b.max_distance = b.min_distance; }, "--max-distance");
  check([](SynthOptions& b) { b.max_distance = 2.6; }, "--max-distance");
  EXPECT_NO_THROW(validate_options(o));
}

TEST(SynthErrors, ProgramRejectsBadFlags) {
  const std::string out = (fresh_dir("flags") / "root").string();
  struct Case {
    std::string args, expect;
  };
  for (const Case& c : std::vector<Case>{
           {"--out " + out + " --sequences 0", "--sequences"},
           {"--out " + out + " --classes 1,x", "--classes"},
           {"--out " + out + " --classes 0", "--classes"},
           {"--out " + out + " --frames 2 --bogus", "bogus"},
           {"--sequences 2", "--out"},
           {"--out " + out + " --mesh-dir /nonexistent/dir", "--mesh-dir"},
           {"--out " + out + " --seed -1", "--seed"},
           {"--out " + out + " --threads 100000", "--threads"},
       }) {
    const auto r = run_program("kgpose_synth", c.args + " --quiet");
    EXPECT_NE(r.code, 0) << c.args;
    EXPECT_NE(r.output.find(c.expect), std::string::npos) << c.args << " -> " << r.output;
  }
  const auto k = run_program("kgpose_keypoints", "--mesh /nonexistent/x.obj");
  EXPECT_NE(k.code, 0);
  EXPECT_NE(k.output.find("x.obj"), std::string::npos) << k.output;
  const auto neg = run_program("kgpose_keypoints", "--mesh /nonexistent/x.obj --seed -3");
  EXPECT_NE(neg.code, 0);
  EXPECT_NE(neg.output.find("--seed"), std::string::npos) << neg.output;
  const auto none = run_program("kgpose_keypoints", "");
  EXPECT_NE(none.code, 0);
  EXPECT_NE(none.output.find("--mesh"), std::string::npos) << none.output;
}

TEST(SynthProgram, GeneratesASmallDatasetWithProgress) {
  const fs::path out = fresh_dir("prog") / "root";
  const auto r =
      run_program("kgpose_synth", "--out " + out.string() +
                                      " --sequences 2 --frames 1 --width 160 --height 120 --classes 3,7,21 "
                                      "--objects-per-frame 2 --seed 3 --threads 2");
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_NE(r.output.find("frame 2/2"), std::string::npos) << r.output;  // progress
  EXPECT_TRUE(fs::exists(out / "data/0001/000001-meta.mat"));
  EXPECT_TRUE(fs::exists(out / "keypoints/061_foam_brick_8_kps.txt"));
  const auto test = kg::data::read_split_list(out / "test_data_list.txt");
  ASSERT_EQ(test.size(), 1u);
  EXPECT_EQ(test[0].rel(), "data/0001/000001");
}

}  // namespace
