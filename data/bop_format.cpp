#include "data/bop_format.h"

#include <cmath>
#include <cstdio>
#include <fstream>
#include <sstream>
#include <string>

#include <Eigen/LU>
#include <nlohmann/json.hpp>

#include "core/atomic_file.h"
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

std::string bop_id(int id) {
  char b[16];
  std::snprintf(b, sizeof b, "%06d", id);
  return b;
}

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

namespace {

// bop_toolkit's save_json layout: "{", one `  "ID": value` line per id in numeric order, "}".
template <typename Map, typename Fn>
void write_id_map(const std::filesystem::path& path, const Map& entries, Fn to_json) {
  std::string text = "{\n";
  size_t i = 0;
  for (const auto& [id, value] : entries) {
    text += "  \"" + std::to_string(id) + "\": " + to_json(id, value).dump();
    text += ++i < entries.size() ? ",\n" : "\n";
  }
  text += "}";
  write_text_atomically(path, text);
}

json flat(const Eigen::Matrix3d& R) {
  json a = json::array();
  for (int i = 0; i < 9; ++i) a.push_back(R(i / 3, i % 3));
  return a;
}

json millimetres(const Eigen::Vector3d& v) { return json::array({v.x() * 1000, v.y() * 1000, v.z() * 1000}); }

json box(const std::array<int, 4>& b) { return json::array({b[0], b[1], b[2], b[3]}); }

}  // namespace

void write_bop_models_info(const std::filesystem::path& path, const std::map<int, BopModelInfo>& models) {
  write_id_map(path, models, [](int, const BopModelInfo& m) {
    json j = {{"diameter", m.diameter * 1000}, {"min_x", m.min.x() * 1000},   {"min_y", m.min.y() * 1000},
              {"min_z", m.min.z() * 1000},     {"size_x", m.size.x() * 1000}, {"size_y", m.size.y() * 1000},
              {"size_z", m.size.z() * 1000}};
    if (!m.symmetries_discrete.empty()) {
      json list = json::array();
      for (const Eigen::Matrix4d& T : m.symmetries_discrete) {
        json a = json::array();
        for (int i = 0; i < 16; ++i) a.push_back(T(i / 4, i % 4) * (i % 4 == 3 && i < 12 ? 1000.0 : 1.0));
        list.push_back(a);
      }
      j["symmetries_discrete"] = list;
    }
    if (!m.symmetries_continuous.empty()) {
      json list = json::array();
      for (const auto& c : m.symmetries_continuous)
        list.push_back(
            {{"axis", json::array({c.axis.x(), c.axis.y(), c.axis.z()})}, {"offset", millimetres(c.offset)}});
      j["symmetries_continuous"] = list;
    }
    return j;
  });
}

void write_bop_scene_gt(const std::filesystem::path& path,
                        const std::map<int, std::vector<BopGtInstance>>& scene_gt) {
  write_id_map(path, scene_gt, [](int, const std::vector<BopGtInstance>& list) {
    json a = json::array();
    for (const BopGtInstance& g : list)
      a.push_back({{"cam_R_m2c", flat(g.R)}, {"cam_t_m2c", millimetres(g.t)}, {"obj_id", g.obj_id}});
    return a;
  });
}

void write_bop_scene_camera(const std::filesystem::path& path, const std::map<int, BopCamera>& cameras,
                            const std::map<int, Eigen::Matrix<double, 3, 4>>& world_to_camera) {
  write_id_map(path, cameras, [&](int id, const BopCamera& c) {
    json j = {{"cam_K", flat(c.K)}, {"depth_scale", c.depth_scale_mm}};
    const auto w = world_to_camera.find(id);
    if (w != world_to_camera.end()) {
      j["cam_R_w2c"] = flat(w->second.leftCols<3>());
      j["cam_t_w2c"] = millimetres(w->second.col(3));
    }
    return j;
  });
}

void write_bop_scene_gt_info(const std::filesystem::path& path,
                             const std::map<int, std::vector<BopGtInfo>>& info) {
  write_id_map(path, info, [](int, const std::vector<BopGtInfo>& list) {
    json a = json::array();
    for (const BopGtInfo& g : list)
      a.push_back({{"bbox_obj", box(g.bbox_obj)},
                   {"bbox_visib", box(g.bbox_visib)},
                   {"px_count_all", g.px_count_all},
                   {"px_count_valid", g.px_count_valid},
                   {"px_count_visib", g.px_count_visib},
                   {"visib_fract", g.visib_fract}});
    return a;
  });
}

void write_bop_targets(const std::filesystem::path& path, const std::vector<BopTarget>& targets) {
  json a = json::array();
  for (const BopTarget& t : targets)
    a.push_back(
        {{"im_id", t.im_id}, {"inst_count", t.inst_count}, {"obj_id", t.obj_id}, {"scene_id", t.scene_id}});
  write_text_atomically(path, a.dump());
}

void write_bop_dataset_camera(const std::filesystem::path& path, const BopDatasetCamera& c) {
  const json j = {{"cx", c.cx},      {"cy", c.cy}, {"depth_scale", c.depth_scale_mm},
                  {"fx", c.fx},      {"fy", c.fy}, {"height", c.height},
                  {"width", c.width}};
  write_text_atomically(path, j.dump());
}

}  // namespace kg::data
