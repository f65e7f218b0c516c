// -meta.mat round trips and every quirk / bad-input case of read_ycb_meta.
#include <fstream>

#include <gtest/gtest.h>
#include <matio.h>

#include "core/check.h"
#include "data/ycb_meta.h"
#include "tiny_dataset.h"

namespace kg::data {
namespace {

namespace fs = std::filesystem;
using testing::fresh_dir;

YcbMeta example_meta(int n) {
  YcbMeta m;
  for (int i = 0; i < n; ++i) {
    m.cls_indexes.push_back(3 + 4 * i);
    Pose34 P;
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 4; ++c) P(r, c) = 0.1 * (r + 1) + 0.01 * c + i;
    m.poses.push_back(P);
  }
  m.K << 1000, 0, 320.5, 0, 1001, 240.25, 0, 0, 1;
  m.has_intrinsic = true;
  m.factor_depth = 10000;
  return m;
}

// Writes a .mat with the given double arrays (name, dims, data) using matio directly.
void write_raw_mat(
    const fs::path& p,
    const std::vector<std::tuple<std::string, std::vector<size_t>, std::vector<double>>>& vars) {
  mat_t* mat = Mat_CreateVer(p.c_str(), nullptr, MAT_FT_MAT5);
  ASSERT_NE(mat, nullptr);
  for (auto [name, dims, data] : vars) {
    matvar_t* v = Mat_VarCreate(name.c_str(), MAT_C_DOUBLE, MAT_T_DOUBLE, static_cast<int>(dims.size()),
                                dims.data(), data.data(), 0);
    ASSERT_EQ(Mat_VarWrite(mat, v, MAT_COMPRESSION_NONE), 0);
    Mat_VarFree(v);
  }
  Mat_Close(mat);
}

std::string error_of(const fs::path& p) {
  try {
    read_ycb_meta(p);
  } catch (const kg::Error& e) {
    return e.what();
  }
  return "";
}

TEST(YcbMeta, RoundTripMultiObject) {
  const auto dir = fresh_dir("meta");
  YcbMeta m = example_meta(3);
  m.center.resize(3, 2);
  m.center << 1, 2, 3, 4, 5, 6;
  Pose34 rt = Pose34::Identity();
  rt(2, 3) = 0.5;
  m.rotation_translation_matrix = rt;
  write_ycb_meta(dir / "a-meta.mat", m);
  const YcbMeta r = read_ycb_meta(dir / "a-meta.mat");
  EXPECT_EQ(r.cls_indexes, m.cls_indexes);
  ASSERT_EQ(r.poses.size(), 3u);
  for (int i = 0; i < 3; ++i) EXPECT_TRUE(r.poses[i].isApprox(m.poses[i], 0)) << i;
  EXPECT_TRUE(r.K.isApprox(m.K, 0));
  EXPECT_TRUE(r.has_intrinsic);
  EXPECT_EQ(r.factor_depth, 10000);
  EXPECT_TRUE(r.center.isApprox(m.center, 0));
  ASSERT_TRUE(r.rotation_translation_matrix.has_value());
  EXPECT_TRUE(r.rotation_translation_matrix->isApprox(rt, 0));
}

TEST(YcbMeta, SingleObjectIsStored3x4AndReadBack) {
  const auto dir = fresh_dir("meta");
  const YcbMeta m = example_meta(1);
  write_ycb_meta(dir / "b-meta.mat", m);
  mat_t* mat = Mat_Open((dir / "b-meta.mat").c_str(), MAT_ACC_RDONLY);
  ASSERT_NE(mat, nullptr);
  matvar_t* v = Mat_VarReadInfo(mat, "poses");
  ASSERT_NE(v, nullptr);
  EXPECT_EQ(v->rank, 2);  // as MATLAB saves a 3x4x1 array
  EXPECT_EQ(v->dims[0], 3u);
  EXPECT_EQ(v->dims[1], 4u);
  Mat_VarFree(v);
  Mat_Close(mat);
  const YcbMeta r = read_ycb_meta(dir / "b-meta.mat");
  ASSERT_EQ(r.poses.size(), 1u);
  EXPECT_TRUE(r.poses[0].isApprox(m.poses[0], 0));
  EXPECT_EQ(r.cls_indexes, std::vector<int>{3});
}

TEST(YcbMeta, NonDoubleClassIndexes) {
  const auto dir = fresh_dir("meta");
  for (MetaClsType t : {MetaClsType::u8, MetaClsType::i32}) {
    const YcbMeta m = example_meta(2);
    write_ycb_meta(dir / "c-meta.mat", m, {t, false, ""});
    mat_t* mat = Mat_Open((dir / "c-meta.mat").c_str(), MAT_ACC_RDONLY);
    matvar_t* v = Mat_VarReadInfo(mat, "cls_indexes");
    EXPECT_EQ(v->class_type, t == MetaClsType::u8 ? MAT_C_UINT8 : MAT_C_INT32);
    Mat_VarFree(v);
    Mat_Close(mat);
    EXPECT_EQ(read_ycb_meta(dir / "c-meta.mat").cls_indexes, m.cls_indexes);
  }
}

TEST(YcbMeta, MissingIntrinsicUsesK1OrK2BySequence) {
  const auto root = fresh_dir("meta");
  std::vector<double> cls = {2}, poses(12, 0.0), fd = {10000};
  poses[0] = poses[4] = poses[8] = 1;
  for (auto [dir, fx] : {std::pair{"data/0012", 1066.778}, {"data/0065", 1077.836}, {"data_syn", 1066.778}}) {
    fs::create_directories(root / dir);
    const auto p = root / dir / "000001-meta.mat";
    write_raw_mat(p, {{"cls_indexes", {1, 1}, cls}, {"poses", {3, 4}, poses}, {"factor_depth", {1, 1}, fd}});
    const YcbMeta r = read_ycb_meta(p);
    EXPECT_FALSE(r.has_intrinsic);
    EXPECT_DOUBLE_EQ(r.K(0, 0), fx) << dir;
    EXPECT_FALSE(r.rotation_translation_matrix.has_value());
    EXPECT_EQ(r.center.rows(), 0);
  }
}

TEST(YcbMeta, FactorDepthComesFromTheFile) {
  const auto dir = fresh_dir("meta");
  YcbMeta m = example_meta(2);
  m.factor_depth = 1000;
  write_ycb_meta(dir / "d-meta.mat", m);
  EXPECT_EQ(read_ycb_meta(dir / "d-meta.mat").factor_depth, 1000);
}

TEST(YcbMetaBadInput, MissingFile) {
  const auto dir = fresh_dir("meta");
  const std::string e = error_of(dir / "nope-meta.mat");
  EXPECT_NE(e.find("missing meta file"), std::string::npos) << e;
  EXPECT_NE(e.find("nope-meta.mat"), std::string::npos) << e;
}

TEST(YcbMetaBadInput, TruncatedOrGarbageFile) {
  const auto dir = fresh_dir("meta");
  write_ycb_meta(dir / "t-meta.mat", example_meta(3), {MetaClsType::f64, true, ""});
  const auto full = fs::file_size(dir / "t-meta.mat");
  fs::resize_file(dir / "t-meta.mat", full / 2);
  std::string e = error_of(dir / "t-meta.mat");
  EXPECT_NE(e.find("t-meta.mat"), std::string::npos) << e;
  EXPECT_NE(e.find("truncated"), std::string::npos) << e;
  // Cut inside the first field too, and uncompressed.
  write_ycb_meta(dir / "u-meta.mat", example_meta(3), {MetaClsType::f64, false, ""});
  fs::resize_file(dir / "u-meta.mat", 140);
  e = error_of(dir / "u-meta.mat");
  EXPECT_NE(e.find("truncated"), std::string::npos) << e;
  { std::ofstream(dir / "g-meta.mat") << "this is not a mat file at all"; }
  e = error_of(dir / "g-meta.mat");
  EXPECT_NE(e.find("g-meta.mat"), std::string::npos) << e;
  EXPECT_NE(e.find("not a readable MATLAB"), std::string::npos) << e;
  // No Level 5 header: libmatio would read it as a version 4 file and allocate the name length bytes 16-19
  // declare (1.7 GB for this 198-byte file, found by fuzzing); it is refused before matio sees it.
  const fs::path v4 = fs::path(KG_FIXTURE_DIR) / "fuzz/meta/version4_name_length.mat";
  ASSERT_TRUE(fs::exists(v4));
  e = error_of(v4);
  EXPECT_NE(e.find("no MAT-file Level 5 header"), std::string::npos) << e;
}

TEST(YcbMetaBadInput, UnexpectedShapesAndValues) {
  const auto dir = fresh_dir("meta");
  std::vector<double> poses(12, 0.0), fd = {10000};
  const auto p = dir / "s-meta.mat";
  write_raw_mat(p, {{"cls_indexes", {1, 1}, {2}},
                    {"poses", {3, 3}, std::vector<double>(9, 0.0)},
                    {"factor_depth", {1, 1}, fd}});
  std::string e = error_of(p);
  EXPECT_NE(e.find("'poses' has shape 3x3"), std::string::npos) << e;

  write_raw_mat(p, {{"cls_indexes", {2, 1}, {2, 30}},
                    {"poses", {3, 4, 2}, std::vector<double>(24, 0.0)},
                    {"factor_depth", {1, 1}, fd}});
  e = error_of(p);
  EXPECT_NE(e.find("class id 30"), std::string::npos) << e;

  write_raw_mat(p, {{"cls_indexes", {2, 1}, {2, 3}}, {"poses", {3, 4}, poses}, {"factor_depth", {1, 1}, fd}});
  e = error_of(p);
  EXPECT_NE(e.find("holds 1 poses but cls_indexes lists 2"), std::string::npos) << e;

  write_raw_mat(p, {{"cls_indexes", {1, 1}, {2}}, {"poses", {3, 4}, poses}});
  e = error_of(p);
  EXPECT_NE(e.find("required field 'factor_depth' is missing"), std::string::npos) << e;

  write_raw_mat(p, {{"cls_indexes", {1, 1}, {2}},
                    {"poses", {3, 4}, poses},
                    {"factor_depth", {1, 1}, fd},
                    {"intrinsic_matrix", {3, 4}, std::vector<double>(12, 1.0)}});
  e = error_of(p);
  EXPECT_NE(e.find("'intrinsic_matrix' has shape 3x4, expected 3x3"), std::string::npos) << e;
  EXPECT_NE(e.find("s-meta.mat"), std::string::npos) << e;
}

}  // namespace
}  // namespace kg::data
