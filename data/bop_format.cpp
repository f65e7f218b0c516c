#include "data/bop_format.h"

#include <cmath>
#include <fstream>
#include <sstream>
#include <string>

#include <Eigen/LU>
#include <nlohmann/json.hpp>

#include "core/check.h"

namespace kg::data {

namespace {

using nlohmann::json;

json read_json(const std::filesystem::path& path) {
  std::ifstream f(path);
  KG_CHECK(f.good(), "cannot open ", path.string());
  std::stringstream text;
  text << f.rdbuf();
  json j = json::parse(text.str(), nullptr, false);
  KG_CHECK(!j.is_discarded(), path.string(), ": not valid JSON");
  return j;
}

// The positive integer of a JSON object key ("12" -> 12).
int key_id(const std::string& key, const std::filesystem::path& path, const char* what) {
  size_t used = 0;
  long v = -1;
  try {
    v = std::stol(key, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  KG_CHECK(used == key.size() && !key.empty() && v >= 0 && v <= 1000000000, path.string(), ": ", what, " '",
           key.substr(0, 40), "' is not an integer id");
  return static_cast<int>(v);
}

std::vector<double> numbers(const json& j, const char* key, size_t n, const std::filesystem::path& path,
                            const std::string& where) {
  KG_CHECK(j.is_object() && j.contains(key) && j[key].is_array() && j[key].size() == n, path.string(), ": ",
           where, ": expected '", key, "' as ", n, " numbers");
  std::vector<double> v;
  for (const json& x : j[key]) {
    KG_CHECK(x.is_number() && std::isfinite(x.get<double>()), path.string(), ": ", where, ": '", key,
             "' holds a value that is not a finite number");
    v.push_back(x.get<double>());
  }
  return v;
}

double number(const json& j, const char* key, const std::filesystem::path& path, const std::string& where) {
  KG_CHECK(j.is_object() && j.contains(key) && j[key].is_number() && std::isfinite(j[key].get<double>()),
           path.string(), ": ", where, ": expected '", key, "' as a finite number");
  return j[key].get<double>();
}

int integer(const json& j, const char* key, const std::filesystem::path& path, const std::string& where) {
  KG_CHECK(j.is_object() && j.contains(key) && j[key].is_number_integer(), path.string(), ": ", where,
           ": expected '", key, "' as an integer");
  const auto v = j[key].get<int64_t>();
  KG_CHECK(v >= -1 && v <= 1000000000, path.string(), ": ", where, ": '", key, "' = ", v, " is out of range");
  return static_cast<int>(v);
}

Eigen::Matrix3d rotation(const std::vector<double>& v, const std::filesystem::path& path,
                         const std::string& where) {
  Eigen::Matrix3d R;
  for (int i = 0; i < 9; ++i) R(i / 3, i % 3) = v[static_cast<size_t>(i)];
  KG_CHECK(
      (R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() <= 1e-3 && R.determinant() > 0,
      path.string(), ": ", where, ": the rotation is not a rotation matrix (|R^T R - I| > 1e-3 or det <= 0)");
  return R;
}

}  // namespace

std::map<int, BopModelInfo> read_bop_models_info(const std::filesystem::path& path) {
  const json j = read_json(path);
  KG_CHECK(j.is_object(), path.string(), ": expected an object of obj_id -> model info");
  std::map<int, BopModelInfo> out;
  for (const auto& [key, m] : j.items()) {
    const int id = key_id(key, path, "object id");
    const std::string where = "object " + key;
    BopModelInfo info;
    info.diameter = number(m, "diameter", path, where) / 1000.0;
    KG_CHECK(info.diameter > 0, path.string(), ": ", where, ": the diameter must be > 0");
    const char* mins[3] = {"min_x", "min_y", "min_z"};
    const char* sizes[3] = {"size_x", "size_y", "size_z"};
    for (int k = 0; k < 3; ++k) {
      info.min[k] = number(m, mins[k], path, where) / 1000.0;
      info.size[k] = number(m, sizes[k], path, where) / 1000.0;
      KG_CHECK(info.size[k] >= 0, path.string(), ": ", where, ": '", sizes[k], "' must be >= 0");
    }
    if (m.contains("symmetries_discrete")) {
      KG_CHECK(m["symmetries_discrete"].is_array(), path.string(), ": ", where,
               ": 'symmetries_discrete' must be a list");
      for (size_t s = 0; s < m["symmetries_discrete"].size(); ++s) {
        const std::string w = where + ", symmetries_discrete[" + std::to_string(s) + "]";
        json wrap = {{"m", m["symmetries_discrete"][s]}};
        const std::vector<double> v = numbers(wrap, "m", 16, path, w);
        Eigen::Matrix4d T;
        for (int i = 0; i < 16; ++i) T(i / 4, i % 4) = v[static_cast<size_t>(i)];
        rotation({T(0, 0), T(0, 1), T(0, 2), T(1, 0), T(1, 1), T(1, 2), T(2, 0), T(2, 1), T(2, 2)}, path, w);
        T.topRightCorner<3, 1>() /= 1000.0;
        info.symmetries_discrete.push_back(T);
      }
    }
    if (m.contains("symmetries_continuous")) {
      KG_CHECK(m["symmetries_continuous"].is_array(), path.string(), ": ", where,
               ": 'symmetries_continuous' must be a list");
      for (size_t s = 0; s < m["symmetries_continuous"].size(); ++s) {
        const std::string w = where + ", symmetries_continuous[" + std::to_string(s) + "]";
        const json& c = m["symmetries_continuous"][s];
        const std::vector<double> axis = numbers(c, "axis", 3, path, w),
                                  offset = numbers(c, "offset", 3, path, w);
        BopModelInfo::Continuous cs;
        cs.axis = Eigen::Vector3d(axis[0], axis[1], axis[2]);
        cs.offset = Eigen::Vector3d(offset[0], offset[1], offset[2]) / 1000.0;
        KG_CHECK(cs.axis.norm() > 0, path.string(), ": ", w, ": the axis has length 0");
        info.symmetries_continuous.push_back(cs);
      }
    }
    out[id] = info;
  }
  return out;
}

std::map<int, std::vector<BopGtInstance>> read_bop_scene_gt(const std::filesystem::path& path) {
  const json j = read_json(path);
  KG_CHECK(j.is_object(), path.string(), ": expected an object of im_id -> list of instances");
  std::map<int, std::vector<BopGtInstance>> out;
  for (const auto& [key, list] : j.items()) {
    const int im = key_id(key, path, "image id");
    KG_CHECK(list.is_array(), path.string(), ": image ", key, ": expected a list of instances");
    std::vector<BopGtInstance>& v = out[im];
    for (size_t i = 0; i < list.size(); ++i) {
      const std::string where = "image " + key + ", instance " + std::to_string(i);
      BopGtInstance g;
      g.obj_id = integer(list[i], "obj_id", path, where);
      KG_CHECK(g.obj_id >= 1, path.string(), ": ", where, ": obj_id must be >= 1");
      g.R = rotation(numbers(list[i], "cam_R_m2c", 9, path, where), path, where);
      const std::vector<double> t = numbers(list[i], "cam_t_m2c", 3, path, where);
      g.t = Eigen::Vector3d(t[0], t[1], t[2]) / 1000.0;
      v.push_back(g);
    }
  }
  return out;
}

std::map<int, BopCamera> read_bop_scene_camera(const std::filesystem::path& path) {
  const json j = read_json(path);
  KG_CHECK(j.is_object(), path.string(), ": expected an object of im_id -> camera");
  std::map<int, BopCamera> out;
  for (const auto& [key, c] : j.items()) {
    const int im = key_id(key, path, "image id");
    const std::string where = "image " + key;
    BopCamera cam;
    const std::vector<double> k = numbers(c, "cam_K", 9, path, where);
    for (int i = 0; i < 9; ++i) cam.K(i / 3, i % 3) = k[static_cast<size_t>(i)];
    KG_CHECK(cam.K(0, 0) > 0 && cam.K(1, 1) > 0, path.string(), ": ", where, ": cam_K needs fx, fy > 0");
    cam.depth_scale_mm = number(c, "depth_scale", path, where);
    KG_CHECK(cam.depth_scale_mm > 0, path.string(), ": ", where, ": depth_scale must be > 0");
    out[im] = cam;
  }
  return out;
}

std::map<int, std::vector<BopGtInfo>> read_bop_scene_gt_info(const std::filesystem::path& path) {
  const json j = read_json(path);
  KG_CHECK(j.is_object(), path.string(), ": expected an object of im_id -> list of instance infos");
  std::map<int, std::vector<BopGtInfo>> out;
  for (const auto& [key, list] : j.items()) {
    const int im = key_id(key, path, "image id");
    KG_CHECK(list.is_array(), path.string(), ": image ", key, ": expected a list");
    for (size_t i = 0; i < list.size(); ++i) {
      const std::string where = "image " + key + ", instance " + std::to_string(i);
      BopGtInfo g;
      const std::vector<double> bo = numbers(list[i], "bbox_obj", 4, path, where);
      const std::vector<double> bv = numbers(list[i], "bbox_visib", 4, path, where);
      for (int k = 0; k < 4; ++k) {
        g.bbox_obj[static_cast<size_t>(k)] = static_cast<int>(bo[static_cast<size_t>(k)]);
        g.bbox_visib[static_cast<size_t>(k)] = static_cast<int>(bv[static_cast<size_t>(k)]);
      }
      g.px_count_all = integer(list[i], "px_count_all", path, where);
      g.px_count_valid = integer(list[i], "px_count_valid", path, where);
      g.px_count_visib = integer(list[i], "px_count_visib", path, where);
      g.visib_fract = number(list[i], "visib_fract", path, where);
      KG_CHECK(g.visib_fract >= 0 && g.visib_fract <= 1, path.string(), ": ", where,
               ": visib_fract must be in [0, 1]");
      out[im].push_back(g);
    }
  }
  return out;
}

std::vector<BopTarget> read_bop_targets(const std::filesystem::path& path) {
  const json j = read_json(path);
  KG_CHECK(j.is_array(), path.string(), ": expected a list of targets");
  std::vector<BopTarget> out;
  for (size_t i = 0; i < j.size(); ++i) {
    const std::string where = "target " + std::to_string(i);
    BopTarget t;
    t.scene_id = integer(j[i], "scene_id", path, where);
    t.im_id = integer(j[i], "im_id", path, where);
    t.obj_id = integer(j[i], "obj_id", path, where);
    t.inst_count = integer(j[i], "inst_count", path, where);
    KG_CHECK(t.scene_id >= 0 && t.im_id >= 0 && t.obj_id >= 1 && t.inst_count >= 1, path.string(), ": ",
             where, ": expected scene_id, im_id >= 0, obj_id >= 1 and inst_count >= 1");
    out.push_back(t);
  }
  return out;
}

}  // namespace kg::data
