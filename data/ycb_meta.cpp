// -meta.mat reading and writing with libmatio (column-major MATLAB arrays, any numeric class on read).
#include "data/ycb_meta.h"

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <memory>
#include <mutex>
#include <string>

#include <matio.h>
#include <Eigen/LU>

#include "core/check.h"
#include "data/atomic_file.h"
#include "data/ycb_classes.h"

namespace kg::data {

namespace fs = std::filesystem;

namespace {

// matio reports problems through a global log function; the default prints to stderr. We keep the last
// message of the calling thread so our kg::Error can carry it instead.
thread_local std::string t_matio_last;
void matio_log(int /*level*/, char* message) { t_matio_last = message ? message : ""; }
std::mutex& matio_mutex() {
  // matio has global state (the log hook, its verbosity); one frame's meta is read in microseconds, so a
  // process-wide lock costs nothing measurable and removes any doubt about its thread safety.
  static std::mutex m;
  return m;
}
void init_matio_log() {
  static std::once_flag once;
  std::call_once(once, [] { Mat_LogInitFunc("kgpose", matio_log); });
}

struct MatCloser {
  void operator()(mat_t* m) const { Mat_Close(m); }
};
struct VarFreer {
  void operator()(matvar_t* v) const { Mat_VarFree(v); }
};
using MatPtr = std::unique_ptr<mat_t, MatCloser>;
using VarPtr = std::unique_ptr<matvar_t, VarFreer>;

std::string dims_str(const matvar_t* v) {
  std::string s;
  for (int i = 0; i < v->rank; ++i) s += (i ? "x" : "") + std::to_string(v->dims[i]);
  return s;
}

size_t numel(const matvar_t* v) {
  size_t n = 1;
  for (int i = 0; i < v->rank; ++i) n *= v->dims[i];
  return n;
}

// All elements of a real numeric array as double, in MATLAB (column-major) order.
std::vector<double> as_doubles(const fs::path& path, const matvar_t* v) {
  KG_CHECK(!v->isComplex, path, ": field '", v->name, "' is complex, expected a real numeric array");
  const size_t n = numel(v);
  KG_CHECK(n == 0 || v->data != nullptr, path, ": field '", v->name, "' has no data (truncated file?)");
  std::vector<double> out(n);
  auto conv = [&](auto tag) {
    using T = decltype(tag);
    const T* p = static_cast<const T*>(v->data);
    for (size_t i = 0; i < n; ++i) out[i] = static_cast<double>(p[i]);
  };
  switch (v->class_type) {
    case MAT_C_DOUBLE: conv(double{}); break;
    case MAT_C_SINGLE: conv(float{}); break;
    case MAT_C_INT8: conv(int8_t{}); break;
    case MAT_C_UINT8: conv(uint8_t{}); break;
    case MAT_C_INT16: conv(int16_t{}); break;
    case MAT_C_UINT16: conv(uint16_t{}); break;
    case MAT_C_INT32: conv(int32_t{}); break;
    case MAT_C_UINT32: conv(uint32_t{}); break;
    case MAT_C_INT64: conv(int64_t{}); break;
    case MAT_C_UINT64: conv(uint64_t{}); break;
    default:
      KG_FAIL(path, ": field '", v->name, "' is not a numeric array (matio class ", int(v->class_type), ")");
  }
  for (size_t i = 0; i < n; ++i)
    KG_CHECK(std::isfinite(out[i]), path, ": field '", v->name, "' has a non-finite value at element ", i);
  return out;
}

// True when the element tags of a MAT v5 file run past its end (a truncated download or copy). matio's
// directory scan just stops there, which would otherwise look like a missing field.
bool mat5_truncated(const fs::path& path) {
  std::error_code ec;
  const auto size = fs::file_size(path, ec);
  if (ec) return false;
  std::FILE* f = std::fopen(path.c_str(), "rb");
  if (!f) return false;
  unsigned char hdr[128];
  bool truncated = std::fread(hdr, 1, 128, f) != 128;
  const bool swap = !truncated && hdr[126] == 'M' && hdr[127] == 'I';
  uint64_t pos = 128;
  while (!truncated && pos < size) {
    unsigned char tag[8];
    if (std::fread(tag, 1, 8, f) != 8) {
      truncated = true;
      break;
    }
    auto u32 = [&](const unsigned char* b) {
      return swap ? (uint32_t(b[0]) << 24 | uint32_t(b[1]) << 16 | uint32_t(b[2]) << 8 | b[3])
                  : (uint32_t(b[3]) << 24 | uint32_t(b[2]) << 16 | uint32_t(b[1]) << 8 | b[0]);
    };
    const uint32_t type = u32(tag), nbytes = u32(tag + 4);
    // Compressed elements (type 15) are not padded; others are padded to 8 bytes.
    const uint64_t len = type == 15 ? nbytes : (uint64_t(nbytes) + 7) / 8 * 8;
    pos += 8 + len;
    if (pos > size + (type == 15 ? 0 : 7))
      truncated = true;
    else if (std::fseek(f, static_cast<long>(pos), SEEK_SET) != 0)
      truncated = true;
  }
  std::fclose(f);
  return truncated;
}

VarPtr read_var(const fs::path& path, mat_t* mat, const char* name, bool required) {
  // Look the name up first (cheap directory scan), so "absent" and "present but unreadable" differ.
  VarPtr info(Mat_VarReadInfo(mat, name));
  if (!info) {
    KG_CHECK(!mat5_truncated(path), path, ": truncated .mat file (field '", name, "' not reached)");
    KG_CHECK(!required, path, ": required field '", name, "' is missing");
    Mat_Rewind(mat);
    return nullptr;
  }
  Mat_Rewind(mat);
  t_matio_last.clear();
  VarPtr v(Mat_VarRead(mat, name));
  Mat_Rewind(mat);
  KG_CHECK(v != nullptr, path, ": field '", name, "' could not be read (truncated or corrupt file?)",
           t_matio_last.empty() ? "" : ": ", t_matio_last);
  return v;
}

// Dimensions with trailing singletons removed: (N,1) -> (N), (3,4,1) -> (3,4).
std::vector<size_t> squeezed_dims(const matvar_t* v) {
  std::vector<size_t> d(v->dims, v->dims + v->rank);
  while (d.size() > 1 && d.back() == 1) d.pop_back();
  return d;
}

Pose34 pose_from(const double* p) {
  Pose34 m;
  for (int c = 0; c < 4; ++c)
    for (int r = 0; r < 3; ++r) m(r, c) = p[r + 3 * c];
  return m;
}

}  // namespace

Eigen::Matrix3d ycb_default_intrinsics(int sequence_id) {
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();
  if (sequence_id >= 60) {
    K(0, 0) = 1077.836;
    K(1, 1) = 1078.189;
    K(0, 2) = 323.7872;
    K(1, 2) = 279.6921;
  } else {
    K(0, 0) = 1066.778;
    K(1, 1) = 1067.487;
    K(0, 2) = 312.9869;
    K(1, 2) = 241.3109;
  }
  return K;
}

int ycb_sequence_id_of(const fs::path& frame_file) {
  const std::string dir = frame_file.parent_path().filename().string();
  if (dir.empty() || dir.size() > 6) return -1;
  for (char c : dir)
    if (c < '0' || c > '9') return -1;
  return std::stoi(dir);
}

namespace {

// A ground-truth pose must be a rotation (orthonormal, det +1) and a translation within sensor range: a
// scaled R (R x 5) or millimetre translations would be scored without complaint otherwise.
void check_pose(const fs::path& path, const Pose34& P, size_t i, int cls) {
  const Eigen::Matrix3d R = P.leftCols<3>();
  const Eigen::Vector3d t = P.col(3);
  KG_CHECK(P.allFinite(), path, ": pose ", i, " (class ", cls, ") holds a non-finite value");
  const double dev = (R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff();
  KG_CHECK(dev <= kMaxRotationError && R.determinant() > 0, path, ": pose ", i, " (class ", cls,
           ") is not a rotation: |R^T R - I| reaches ", dev, ", det R = ", R.determinant(),
           " (expected an orthonormal R with det +1, within ", kMaxRotationError,
           "; a scaled or mirrored matrix?)");
  KG_CHECK(t.norm() <= kMaxTranslation, path, ": pose ", i, " (class ", cls, ") puts the object ", t.norm(),
           " m from the camera, more than ", kMaxTranslation, " m (expected metres; millimetres?)");
}

}  // namespace

void check_meta_poses(const YcbMeta& meta, const fs::path& path) {
  for (size_t i = 0; i < meta.poses.size(); ++i)
    check_pose(path, meta.poses[i], i, i < meta.cls_indexes.size() ? meta.cls_indexes[i] : 0);
}

namespace {

// Whether the file starts with a MAT-file Level 5 header (versions 5 to 7.3): 128 bytes whose last two are
// the endian mark "IM" or "MI". Checked before libmatio opens it: without one, matio falls back to the
// version 4 reader, which allocates a name of whatever length bytes 16-19 declare (a 200-byte damaged file
// took 1.7 GB).
bool has_level5_header(const fs::path& path) {
  std::ifstream f(path, std::ios::binary);
  char head[128];
  if (!f.read(head, sizeof head)) return false;
  return (head[126] == 'I' && head[127] == 'M') || (head[126] == 'M' && head[127] == 'I');
}

}  // namespace

YcbMeta read_ycb_meta(const fs::path& path) {
  KG_CHECK(fs::exists(path), "missing meta file ", path);
  KG_CHECK(has_level5_header(path), path,
           ": not a readable MATLAB .mat file: no MAT-file Level 5 header (128 bytes "
           "ending in the endian mark 'IM' or 'MI'); YCB-Video's -meta.mat files are MAT 5 "
           "(scipy.io.savemat's default)");
  init_matio_log();
  std::lock_guard<std::mutex> lock(matio_mutex());
  t_matio_last.clear();
  MatPtr mat(Mat_Open(path.c_str(), MAT_ACC_RDONLY));
  KG_CHECK(mat != nullptr, path, ": not a readable MATLAB .mat file", t_matio_last.empty() ? "" : ": ",
           t_matio_last);
  YcbMeta meta;

  // cls_indexes: any numeric class; (N,1), (1,N) or a scalar.
  VarPtr cls = read_var(path, mat.get(), "cls_indexes", true);
  {
    const auto d = squeezed_dims(cls.get());
    const bool vector_shape = cls->rank == 2 && (cls->dims[0] == 1 || cls->dims[1] == 1);
    KG_CHECK(vector_shape && d.size() == 1, path, ": field 'cls_indexes' has shape ", dims_str(cls.get()),
             ", expected (N,1)");
    for (double c : as_doubles(path, cls.get())) {
      KG_CHECK(c == std::floor(c) && c >= 1 && c <= kNumYcbObjects, path, ": cls_indexes holds class id ", c,
               ", expected an integer in 1..", kNumYcbObjects);
      meta.cls_indexes.push_back(static_cast<int>(c));
    }
  }
  const size_t n = meta.cls_indexes.size();

  // poses: 3x4xN, or 3x4 when N = 1 (MATLAB drops trailing singleton dimensions).
  VarPtr poses = read_var(path, mat.get(), "poses", true);
  {
    const auto d = squeezed_dims(poses.get());
    const bool ok = d.size() >= 2 && d.size() <= 3 && d[0] == 3 && d[1] == 4;
    KG_CHECK(ok, path, ": field 'poses' has shape ", dims_str(poses.get()),
             ", expected 3x4xN (or 3x4 for one object)");
    const size_t np = d.size() == 3 ? d[2] : 1;
    KG_CHECK(np == n, path, ": field 'poses' holds ", np, " poses but cls_indexes lists ", n, " objects");
    const auto v = as_doubles(path, poses.get());
    for (size_t i = 0; i < np; ++i) meta.poses.push_back(pose_from(v.data() + 12 * i));
  }

  VarPtr fd = read_var(path, mat.get(), "factor_depth", true);
  {
    KG_CHECK(numel(fd.get()) == 1, path, ": field 'factor_depth' has shape ", dims_str(fd.get()),
             ", expected 1x1");
    meta.factor_depth = as_doubles(path, fd.get())[0];
    KG_CHECK(meta.factor_depth > 0, path, ": factor_depth is ", meta.factor_depth, ", expected > 0");
  }

  if (VarPtr k = read_var(path, mat.get(), "intrinsic_matrix", false)) {
    KG_CHECK(k->rank == 2 && k->dims[0] == 3 && k->dims[1] == 3, path,
             ": field 'intrinsic_matrix' has shape ", dims_str(k.get()), ", expected 3x3");
    const auto v = as_doubles(path, k.get());
    for (int c = 0; c < 3; ++c)
      for (int r = 0; r < 3; ++r) meta.K(r, c) = v[r + 3 * c];
    KG_CHECK(meta.K(0, 0) > 0 && meta.K(1, 1) > 0, path, ": intrinsic_matrix has non-positive focal lengths");
    meta.has_intrinsic = true;
  } else {
    meta.K = ycb_default_intrinsics(ycb_sequence_id_of(path));
  }

  if (VarPtr c = read_var(path, mat.get(), "center", false)) {
    const auto v = as_doubles(path, c.get());
    if (!v.empty()) {
      KG_CHECK(c->rank == 2 && c->dims[0] == n && c->dims[1] == 2, path, ": field 'center' has shape ",
               dims_str(c.get()), ", expected ", n, "x2");
      meta.center.resize(static_cast<Eigen::Index>(n), 2);
      for (size_t i = 0; i < n; ++i) {
        meta.center(static_cast<Eigen::Index>(i), 0) = v[i];
        meta.center(static_cast<Eigen::Index>(i), 1) = v[i + n];
      }
    }
  }

  if (VarPtr rt = read_var(path, mat.get(), "rotation_translation_matrix", false)) {
    KG_CHECK(rt->rank == 2 && rt->dims[0] == 3 && rt->dims[1] == 4, path,
             ": field 'rotation_translation_matrix' has shape ", dims_str(rt.get()), ", expected 3x4");
    meta.rotation_translation_matrix = pose_from(as_doubles(path, rt.get()).data());
  }
  return meta;
}

namespace {

void write_var(const fs::path& path, mat_t* mat, const char* name, matio_classes cls, matio_types type,
               std::vector<size_t> dims, void* data, bool compress) {
  VarPtr v(
      Mat_VarCreate(name, cls, type, static_cast<int>(dims.size()), dims.data(), data, MAT_F_DONT_COPY_DATA));
  KG_CHECK(v != nullptr, path, ": cannot create field '", name, "'");
  const int rc = Mat_VarWrite(mat, v.get(), compress ? MAT_COMPRESSION_ZLIB : MAT_COMPRESSION_NONE);
  KG_CHECK(rc == 0, path, ": cannot write field '", name, "'", t_matio_last.empty() ? "" : ": ",
           t_matio_last);
}

}  // namespace

void write_ycb_meta(const fs::path& path, const YcbMeta& meta, const MetaWriteOptions& opt) {
  const size_t n = meta.cls_indexes.size();
  KG_CHECK(meta.poses.size() == n, "write_ycb_meta ", path, ": ", meta.poses.size(), " poses for ", n,
           " classes");
  KG_CHECK(meta.center.rows() == 0 || static_cast<size_t>(meta.center.rows()) == n, "write_ycb_meta ", path,
           ": center has ", meta.center.rows(), " rows, expected ", n);
  init_matio_log();
  write_atomically(path, [&](const fs::path& tmp) {
    std::lock_guard<std::mutex> lock(matio_mutex());
    MatPtr mat(Mat_CreateVer(tmp.c_str(), opt.header.empty() ? nullptr : opt.header.c_str(), MAT_FT_MAT5));
    KG_CHECK(mat != nullptr, "cannot create ", tmp);

    std::vector<double> cls_d(meta.cls_indexes.begin(), meta.cls_indexes.end());
    std::vector<uint8_t> cls_u8(meta.cls_indexes.begin(), meta.cls_indexes.end());
    std::vector<int32_t> cls_i32(meta.cls_indexes.begin(), meta.cls_indexes.end());
    switch (opt.cls_type) {
      case MetaClsType::f64:
        write_var(tmp, mat.get(), "cls_indexes", MAT_C_DOUBLE, MAT_T_DOUBLE, {n, 1}, cls_d.data(),
                  opt.compress);
        break;
      case MetaClsType::u8:
        write_var(tmp, mat.get(), "cls_indexes", MAT_C_UINT8, MAT_T_UINT8, {n, 1}, cls_u8.data(),
                  opt.compress);
        break;
      case MetaClsType::i32:
        write_var(tmp, mat.get(), "cls_indexes", MAT_C_INT32, MAT_T_INT32, {n, 1}, cls_i32.data(),
                  opt.compress);
        break;
    }

    std::vector<double> poses(12 * n);
    for (size_t i = 0; i < n; ++i)
      for (int c = 0; c < 4; ++c)
        for (int r = 0; r < 3; ++r) poses[12 * i + r + 3 * c] = meta.poses[i](r, c);
    std::vector<size_t> pdims = n == 1 ? std::vector<size_t>{3, 4} : std::vector<size_t>{3, 4, n};
    write_var(tmp, mat.get(), "poses", MAT_C_DOUBLE, MAT_T_DOUBLE, pdims, poses.data(), opt.compress);

    double fd = meta.factor_depth;
    write_var(tmp, mat.get(), "factor_depth", MAT_C_DOUBLE, MAT_T_DOUBLE, {1, 1}, &fd, opt.compress);

    std::vector<double> K(9);
    for (int c = 0; c < 3; ++c)
      for (int r = 0; r < 3; ++r) K[r + 3 * c] = meta.K(r, c);
    write_var(tmp, mat.get(), "intrinsic_matrix", MAT_C_DOUBLE, MAT_T_DOUBLE, {3, 3}, K.data(), opt.compress);

    if (meta.center.rows() > 0) {
      std::vector<double> c(2 * n);
      for (size_t i = 0; i < n; ++i) {
        c[i] = meta.center(static_cast<Eigen::Index>(i), 0);
        c[i + n] = meta.center(static_cast<Eigen::Index>(i), 1);
      }
      write_var(tmp, mat.get(), "center", MAT_C_DOUBLE, MAT_T_DOUBLE, {n, 2}, c.data(), opt.compress);
    }
    if (meta.rotation_translation_matrix) {
      std::vector<double> rt(12);
      for (int c = 0; c < 4; ++c)
        for (int r = 0; r < 3; ++r) rt[r + 3 * c] = (*meta.rotation_translation_matrix)(r, c);
      write_var(tmp, mat.get(), "rotation_translation_matrix", MAT_C_DOUBLE, MAT_T_DOUBLE, {3, 4}, rt.data(),
                opt.compress);
    }
    mat.reset();
  });
}

}  // namespace kg::data
