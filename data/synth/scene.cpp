// Scene layout (resting poses, non-overlapping footprints), camera orbit, frame rendering and annotations.
#include "data/synth/scene.h"

#include <algorithm>
#include <cmath>

#include <opencv2/imgproc.hpp>

#include "core/check.h"

namespace kg::data::synth {
namespace {

constexpr double kPi = 3.14159265358979;

using Iso = Eigen::Isometry3d;
using V2 = Eigen::Vector2d;
using V3 = Eigen::Vector3d;

/// Oriented rectangle on the plane (footprint of a placed object).
struct Footprint {
  V2 c;
  V2 axis[2];
  double half[2];
};

bool separated_on(const Footprint& a, const Footprint& b, const V2& ax) {
  auto radius = [&](const Footprint& f) {
    return f.half[0] * std::abs(f.axis[0].dot(ax)) + f.half[1] * std::abs(f.axis[1].dot(ax));
  };
  return std::abs((b.c - a.c).dot(ax)) > radius(a) + radius(b);
}

bool overlap(const Footprint& a, const Footprint& b) {
  for (const Footprint* f : {&a, &b})
    for (const V2& ax : f->axis)
      if (separated_on(a, b, ax)) return false;
  return true;
}

std::shared_ptr<const TexturedMesh> make_plane(Generator& g) {
  auto m = std::make_shared<TexturedMesh>();
  const float half = 2.0f, repeat = 0.5f;  // 4 m × 4 m, texture repeats every 0.5 m
  const int n = 8;                         // subdivided so near-plane clipping stays local
  for (int j = 0; j <= n; ++j)
    for (int i = 0; i <= n; ++i) {
      const float x = -half + 2 * half * static_cast<float>(i) / n,
                  y = -half + 2 * half * static_cast<float>(j) / n;
      m->positions.emplace_back(x, y, 0.f);
      m->normals.emplace_back(0.f, 0.f, 1.f);
      m->uvs.emplace_back(x / repeat, y / repeat);
    }
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i) {
      const int a = j * (n + 1) + i;
      m->triangles.emplace_back(a, a + 1, a + n + 2);
      m->triangles.emplace_back(a, a + n + 2, a + n + 1);
    }
  m->texture = Texture(256, 256);
  m->texture.repeat = true;
  const float h = static_cast<float>(g.uniform()), s = static_cast<float>(g.uniform(0.1, 0.5));
  const Rgb a = hsv(h, s, static_cast<float>(g.uniform(0.45, 0.85)));
  const Rgb b =
      hsv(h + static_cast<float>(g.uniform(-0.08, 0.08)), s, static_cast<float>(g.uniform(0.2, 0.5)));
  const uint32_t seed = g.next_u32();
  Painter p;
  switch (g.randint(4)) {
    case 0: p = wood(a, b, seed); break;
    case 1: p = tiles(a, b, 2); break;
    case 2: p = cloth(a, b, seed); break;
    default: p = mottled(a, b, 8.f, seed); break;
  }
  paint_rect(m->texture, 0, 0, 256, 256, p);
  return m;
}

Iso look_at(const V3& eye, const V3& target, double roll) {
  const V3 f = (target - eye).normalized();
  V3 up = V3::UnitZ();
  if (std::abs(f.dot(up)) > 0.99) up = V3::UnitY();
  const V3 r = f.cross(up).normalized();
  const V3 d = f.cross(r);
  Eigen::Matrix3d R;  // rows: camera x (right), y (down), z (forward) in world coordinates
  R.row(0) = r.transpose();
  R.row(1) = d.transpose();
  R.row(2) = f.transpose();
  R = Eigen::AngleAxisd(roll, V3::UnitZ()).toRotationMatrix() * R;
  Iso T = Iso::Identity();
  T.linear() = R;
  T.translation() = -R * eye;
  return T;
}

/// Cast shadows of the objects (on the plane and on each other) from a shadow map: the objects rendered from
/// a distant camera along the light direction (nearly orthographic), 3×3 percentage-closer filtering. A pixel
/// in shadow keeps only the ambient part of its shading: colour × ambient / (ambient + diffuse · cos).
void apply_shadows(const PinholeCamera& cam, const std::vector<DrawItem>& items, const GBuffer& gb,
                   const Lighting& light, const Iso& T_cw, const V3& to_light_world, const SceneLayout& L,
                   const ObjectLibrary& lib, std::vector<float>& rgb) {
  constexpr int kSize = 512;
  constexpr double kDistance = 8.0, kHalfExtent = 0.6, kBias = 0.004;
  const Iso T_lw = look_at(L.target + kDistance * to_light_world, L.target, 0.0);
  PinholeCamera lc;
  lc.width = lc.height = kSize;
  lc.fx = lc.fy = 0.5 * kSize * kDistance / kHalfExtent;
  lc.cx = lc.cy = 0.5 * kSize;
  std::vector<DrawItem> casters;
  for (size_t i = 0; i < L.objects.size(); ++i)
    casters.push_back(
        {lib[L.objects[i].cls - 1].get(), (T_lw * L.objects[i].world_from_object).cast<float>(), 0});
  GBuffer sm;
  rasterize(lc, casters, sm, 1.0f);
  const Iso T_lc = T_lw * T_cw.inverse();
  const Eigen::Vector3f L_cam = light.to_light.normalized();
  for (int p = 0; p < gb.width * gb.height; ++p) {
    if (gb.item[p] < 0) continue;
    const int x = p % gb.width, y = p / gb.width;
    const double z = gb.depth[p];
    const V3 pc((x - cam.cx) / cam.fx * z, (y - cam.cy) / cam.fy * z, z);
    const V3 pl = T_lc * pc;
    const double u = lc.fx * pl.x() / pl.z() + lc.cx, v = lc.fy * pl.y() / pl.z() + lc.cy;
    const int iu = static_cast<int>(std::lround(u)), iv = static_cast<int>(std::lround(v));
    int blocked = 0, samples = 0;
    for (int dv = -1; dv <= 1; ++dv)
      for (int du = -1; du <= 1; ++du) {
        const int su = iu + du, sv = iv + dv;
        if (su < 0 || sv < 0 || su >= kSize || sv >= kSize) continue;
        ++samples;
        const size_t q = static_cast<size_t>(sv) * kSize + su;
        blocked += sm.item[q] >= 0 && sm.depth[q] + kBias < pl.z();
      }
    if (blocked == 0) continue;
    Eigen::Vector3f n = gbuffer_normal(items, gb, p);
    const Eigen::Vector3f view = -pc.cast<float>().normalized();
    if (n.dot(view) < 0) n = -n;
    const float lit = light.ambient + light.diffuse * std::max(0.f, n.dot(L_cam));
    const float keep = light.ambient / std::max(lit, 1e-6f);
    const float f = 1.f - (1.f - keep) * static_cast<float>(blocked) / static_cast<float>(samples);
    for (int k = 0; k < 3; ++k) rgb[static_cast<size_t>(p) * 3 + k] *= f;
  }
}

}  // namespace

Eigen::Matrix3d rest_rotation(int k) {
  KG_CHECK(k >= 0 && k < 6, "rest_rotation: face ", k, " outside 0..5");
  switch (k) {
    case 0: return Eigen::Matrix3d::Identity();                             // natural: -z down
    case 1: return Eigen::AngleAxisd(kPi, V3::UnitX()).toRotationMatrix();  // +z down
    case 2: return Eigen::AngleAxisd(kPi / 2, V3::UnitX()).toRotationMatrix();
    case 3: return Eigen::AngleAxisd(-kPi / 2, V3::UnitX()).toRotationMatrix();
    case 4: return Eigen::AngleAxisd(kPi / 2, V3::UnitY()).toRotationMatrix();
    default: return Eigen::AngleAxisd(-kPi / 2, V3::UnitY()).toRotationMatrix();
  }
}

std::vector<int> stable_rest_faces(const TexturedMesh& m) {
  Eigen::Vector3d com = Eigen::Vector3d::Zero();
  double area = 0;
  for (const auto& t : m.triangles) {
    const Eigen::Vector3d a = m.positions[t[0]].cast<double>(), b = m.positions[t[1]].cast<double>(),
                          c = m.positions[t[2]].cast<double>();
    const double w = 0.5 * (b - a).cross(c - a).norm();
    com += w * (a + b + c) / 3.0;
    area += w;
  }
  com /= std::max(area, 1e-12);
  std::vector<int> out{0};
  for (int k = 1; k < 6; ++k) {
    const Eigen::Matrix3d R = rest_rotation(k);
    double zmin = 1e9;
    for (const auto& p : m.positions) zmin = std::min(zmin, (R * p.cast<double>()).z());
    Eigen::AlignedBox2d contact, extent;
    for (const auto& p : m.positions) {
      const Eigen::Vector3d q = R * p.cast<double>();
      extent.extend(q.head<2>());
      if (q.z() < zmin + 0.003) contact.extend(q.head<2>());
    }
    // The centre of mass must sit inside the contact box by 10 % of the object's size along each axis, so
    // narrow supports (a handle, a rim edge) do not count.
    const Eigen::Vector2d c = (R * com).head<2>();
    const Eigen::Vector2d margin = 0.1 * extent.sizes();
    if ((c.array() >= (contact.min() + margin).array()).all() &&
        (c.array() <= (contact.max() - margin).array()).all())
      out.push_back(k);
  }
  return out;
}

Eigen::Matrix3d default_intrinsics(int width, int height) {
  const double sx = width / 640.0, sy = height / 480.0;
  Eigen::Matrix3d K;
  K << 1066.778 * sx, 0, 312.9869 * sx, 0, 1067.487 * sy, 241.3109 * sy, 0, 0, 1;
  return K;
}

SceneLayout make_layout(const ObjectLibrary& lib, const SceneOptions& opt, uint64_t seed, int sequence) {
  KG_CHECK(!opt.classes.empty(), "make_layout: no classes to draw from");
  for (int c : opt.classes)
    KG_CHECK(c >= 1 && c <= 21 && lib[c - 1], "make_layout: class ", c, " has no mesh in the library");
  const int nc = static_cast<int>(opt.classes.size());
  // Sequence t draws its object count first from its own stream, so every sequence's count is known here.
  auto objects_of = [&](Generator& gt) {
    const int kt = opt.objects_per_frame > 0 ? opt.objects_per_frame : 3 + static_cast<int>(gt.randint(4));
    return std::min(kt, nc);
  };
  Generator g = Generator::derive(seed, {0x5ce4e, static_cast<uint64_t>(sequence)});
  const int k = objects_of(g);
  // Classes come from a stream of independent seeded shuffles of opt.classes (round r = shuffle r); sequence
  // s takes the next k distinct classes from position sum_{t<s} k_t. Every class thus appears about equally
  // often over consecutive sequences, and which classes share a scene changes from round to round.
  int64_t pos = 0;
  for (int t = 0; t < sequence; ++t) {
    Generator gt = Generator::derive(seed, {0x5ce4e, static_cast<uint64_t>(t)});
    pos += objects_of(gt);
  }
  std::vector<int> round_order;
  int64_t round = -1;
  std::vector<int> chosen;
  for (int64_t q = pos; static_cast<int>(chosen.size()) < k; ++q) {
    if (q / nc != round) {
      round = q / nc;
      round_order = opt.classes;
      Generator gs = Generator::derive(seed, {0xc1a55, static_cast<uint64_t>(round)});
      shuffle(round_order.begin(), round_order.end(), gs);
    }
    const int c = round_order[q % nc];
    if (std::find(chosen.begin(), chosen.end(), c) == chosen.end()) chosen.push_back(c);
  }

  SceneLayout L;
  std::vector<Footprint> placed;
  double region = 0.04 + 0.015 * k;
  for (int cls : chosen) {
    const TexturedMesh& m = *lib[cls - 1];
    const std::vector<int> rests = stable_rest_faces(m);
    bool ok = false;
    for (int attempt = 0; attempt < 400 && !ok; ++attempt) {
      // The natural side most often, else any other stable face.
      const double rr = g.uniform();
      const int rest = (rr < 0.6 || rests.size() == 1) ? rests[0] : rests[1 + g.randint(rests.size() - 1)];
      const Eigen::Matrix3d R0 = rest_rotation(rest);
      Eigen::AlignedBox3d bb;
      for (const auto& p : m.positions) bb.extend(R0 * p.cast<double>());
      const double yaw = g.uniform(0, 2 * kPi);
      const V2 pos(g.uniform(-region, region), g.uniform(-region, region));
      const Eigen::Matrix2d Ry = Eigen::Rotation2Dd(yaw).toRotationMatrix();
      Footprint fp;
      fp.c = pos + Ry * bb.center().head<2>();
      fp.axis[0] = Ry.col(0);
      fp.axis[1] = Ry.col(1);
      fp.half[0] = 0.5 * bb.sizes().x() + 0.004;
      fp.half[1] = 0.5 * bb.sizes().y() + 0.004;
      ok = std::none_of(placed.begin(), placed.end(), [&](const Footprint& o) { return overlap(fp, o); });
      if (!ok) {
        region *= 1.03;  // loosen the cluster when it is crowded
        continue;
      }
      placed.push_back(fp);
      Iso T = Iso::Identity();
      T.linear() = Eigen::AngleAxisd(yaw, V3::UnitZ()).toRotationMatrix() * R0;
      T.translation() = V3(pos.x(), pos.y(), -bb.min().z());
      L.objects.push_back({cls, T});
    }
    KG_CHECK(ok, "make_layout: could not place class ", cls, " without overlap");
  }
  // Camera target: the footprints' centre; distance such that the cluster fits the view.
  V2 c = V2::Zero();
  for (const auto& f : placed) c += f.c;
  c /= static_cast<double>(placed.size());
  double radius = 0;
  for (const auto& f : placed) radius = std::max(radius, (f.c - c).norm() + std::hypot(f.half[0], f.half[1]));
  L.target = V3(c.x(), c.y(), 0.03);
  const double half_fov = std::atan(0.5 * opt.height / opt.K(1, 1));
  const double fit = std::clamp(radius / (0.9 * std::tan(half_fov)), opt.min_distance, opt.max_distance);
  L.dist0 = g.uniform(fit, std::max(fit, opt.max_distance - 0.05));
  L.dist_amp = 0.05;
  L.az0 = g.uniform(0, 2 * kPi);
  L.az_rate = (g.bernoulli(0.5) ? 1 : -1) * g.uniform(0.01, 0.04);
  L.el0 = g.uniform(35, 60) * kPi / 180;
  L.el_amp = g.uniform(3, 10) * kPi / 180;
  L.phase = g.uniform(0, 2 * kPi);
  const double la = g.uniform(0, 2 * kPi), le = g.uniform(35, 85) * kPi / 180;
  L.light_dir_world = V3(std::cos(le) * std::cos(la), std::cos(le) * std::sin(la), std::sin(le));
  L.plane = make_plane(g);
  L.background = hsv(static_cast<float>(g.uniform()), 0.1f, static_cast<float>(g.uniform(0.3, 0.8)));
  return L;
}

Eigen::Isometry3d camera_from_world(const SceneLayout& L, int frame) {
  const double f = frame;
  const double az = L.az0 + L.az_rate * f;
  const double el = L.el0 + L.el_amp * std::sin(0.07 * f + L.phase);
  const double d = std::clamp(L.dist0 + L.dist_amp * std::sin(0.05 * f + 2 * L.phase), 0.6, 1.3);
  const V3 eye = L.target + d * V3(std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el));
  const double roll = 0.04 * std::sin(0.11 * f + L.phase);
  return look_at(eye, L.target, roll);
}

SynthFrame render_frame(const ObjectLibrary& lib, const SceneLayout& L, const SceneOptions& opt,
                        uint64_t seed, int sequence, int frame) {
  Generator g = Generator::derive(seed, {static_cast<uint64_t>(sequence), static_cast<uint64_t>(frame)});
  const PinholeCamera cam = PinholeCamera::from_K(opt.K, opt.width, opt.height);
  const Iso T_cw = camera_from_world(L, frame);
  const int n = static_cast<int>(L.objects.size());
  std::vector<DrawItem> items;
  std::vector<Iso> poses;
  for (int i = 0; i < n; ++i) {
    const Iso T_co = T_cw * L.objects[i].world_from_object;
    poses.push_back(T_co);
    items.push_back({lib[L.objects[i].cls - 1].get(), T_co.cast<float>(), i});
  }
  items.push_back({L.plane.get(), T_cw.cast<float>(), n});
  GBuffer gb;
  rasterize(cam, items, gb);

  // Lighting: the sequence's light, jittered per frame, in the camera frame.
  Lighting light;
  V3 ld = L.light_dir_world + 0.1 * V3(g.normal(), g.normal(), g.normal());
  light.to_light = (T_cw.linear() * ld.normalized()).cast<float>();
  const float warm = static_cast<float>(g.uniform(-0.08, 0.08));
  light.colour = Eigen::Vector3f(1.f + warm, 1.f, 1.f - warm);
  light.ambient = static_cast<float>(g.uniform(0.25, 0.45));
  light.diffuse = static_cast<float>(g.uniform(0.55, 0.85));
  light.specular = static_cast<float>(g.uniform(0.05, 0.25));
  std::vector<float> rgb;
  shade(cam, items, gb, light, L.background, rgb);
  apply_shadows(cam, items, gb, light, T_cw, ld.normalized(), L, lib, rgb);

  const int W = opt.width, H = opt.height;
  SynthFrame out;
  // Colour: exposure, a slight optical blur, sensor noise, 8-bit.
  cv::Mat img(H, W, CV_32FC3, rgb.data());
  const double exposure = g.uniform(0.85, 1.15);
  cv::Mat blurred;
  cv::GaussianBlur(img, blurred, cv::Size(3, 3), 0.6 * W / 640.0 + 0.2);
  out.color.create(H, W, CV_8UC3);
  for (int y = 0; y < H; ++y) {
    const float* src = blurred.ptr<float>(y);
    uint8_t* dst = out.color.ptr<uint8_t>(y);
    for (int x = 0; x < 3 * W; ++x) {
      const double v = src[x] * exposure + 0.01 * g.normal();
      dst[x] = static_cast<uint8_t>(std::clamp(std::lround(v * 255.0), 0L, 255L));
    }
  }
  // Label and incidence cosines.
  out.label = cv::Mat(H, W, CV_8UC1, cv::Scalar(0));
  std::vector<float> cosine(static_cast<size_t>(W) * H, 1.f);
  for (int p = 0; p < W * H; ++p) {
    if (gb.item[p] < 0) continue;
    if (gb.item[p] < n) out.label.data[p] = static_cast<uint8_t>(L.objects[gb.item[p]].cls);
    const int x = p % W, y = p / W;
    const Eigen::Vector3f ray = Eigen::Vector3f(static_cast<float>((x - cam.cx) / cam.fx),
                                                static_cast<float>((y - cam.cy) / cam.fy), 1.f)
                                    .normalized();
    cosine[p] = std::abs(gbuffer_normal(items, gb, p).dot(ray));
  }
  out.depth = simulate_depth(gb.depth, cosine, W, H, opt.sensor, g);
  out.clean_depth = gb.depth;

  // Annotations.
  YcbMeta& meta = out.meta;
  meta.K = opt.K;
  meta.has_intrinsic = true;
  meta.factor_depth = opt.sensor.factor_depth;
  meta.center.resize(n, 2);
  for (int i = 0; i < n; ++i) {
    const int cls = L.objects[i].cls;
    meta.cls_indexes.push_back(cls);
    meta.poses.push_back(poses[i].matrix().topRows<3>());
    const V3 t = poses[i].translation();
    meta.center(i, 0) = cam.fx * t.x() / t.z() + cam.cx;
    meta.center(i, 1) = cam.fy * t.y() / t.z() + cam.cy;
    double x1 = 1e30, y1 = 1e30, x2 = -1e30, y2 = -1e30;
    for (const auto& pm : lib[cls - 1]->positions) {
      const V3 pc = poses[i] * pm.cast<double>();
      if (pc.z() <= 0.01) continue;
      const double u = cam.fx * pc.x() / pc.z() + cam.cx, v = cam.fy * pc.y() / pc.z() + cam.cy;
      x1 = std::min(x1, u);
      y1 = std::min(y1, v);
      x2 = std::max(x2, u);
      y2 = std::max(y2, v);
    }
    Box2d b;
    b.cls = cls;
    b.x1 = std::clamp(x1, 0.0, W - 1.0);
    b.y1 = std::clamp(y1, 0.0, H - 1.0);
    b.x2 = std::clamp(x2, 0.0, W - 1.0);
    b.y2 = std::clamp(y2, 0.0, H - 1.0);
    out.boxes.push_back(b);
  }
  meta.rotation_translation_matrix = Pose34(T_cw.matrix().topRows<3>());
  return out;
}

}  // namespace kg::data::synth
