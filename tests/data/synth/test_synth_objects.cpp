// Built-in procedural objects (dimensions, symmetry in geometry and texture, orientation shown by the texture
// at the demo's scale) and the rasteriser.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <map>
#include <set>

#include "core/check.h"

#include "data/synth/rasterizer.h"
#include "data/synth/scene.h"
#include "data/synth/ycb_objects.h"
#include "data/ycb_classes.h"

namespace {

using namespace kg::data::synth;

PinholeCamera small_camera() { return PinholeCamera::from_K(default_intrinsics(320, 240), 320, 240); }

/// The demo's 160×120 camera: YCB-Video's K scaled by 1/4.
PinholeCamera demo_camera() { return PinholeCamera::from_K(default_intrinsics(160, 120), 160, 120); }

/// Renders one mesh at `pose`; returns the shaded image and fills the G-buffer.
std::vector<float> render(const TexturedMesh& m, const Eigen::Isometry3f& pose, GBuffer& gb,
                          const PinholeCamera& cam = small_camera()) {
  const std::vector<DrawItem> items = {{&m, pose, 0}};
  rasterize(cam, items, gb);
  Lighting light;
  light.to_light = Eigen::Vector3f(0.2f, -0.5f, -1.f).normalized();
  std::vector<float> rgb;
  shade(cam, items, gb, light, Eigen::Vector3f::Zero(), rgb);
  return rgb;
}

Eigen::Isometry3f view_pose() {
  Eigen::Isometry3f T = Eigen::Isometry3f::Identity();
  T.linear() = (Eigen::AngleAxisf(0.7f, Eigen::Vector3f(1, 0.3f, 0.2f).normalized())).toRotationMatrix();
  T.translation() = Eigen::Vector3f(0.01f, -0.005f, 0.55f);
  return T;
}

/// Mean absolute colour difference over pixels covered in either image, and mask IoU.
std::pair<double, double> compare(const std::vector<float>& a, const GBuffer& ga, const std::vector<float>& b,
                                  const GBuffer& gb) {
  double diff = 0;
  long n = 0, inter = 0, uni = 0;
  for (size_t p = 0; p < ga.item.size(); ++p) {
    const bool ia = ga.item[p] >= 0, ib = gb.item[p] >= 0;
    inter += ia && ib;
    uni += ia || ib;
    if (!(ia && ib)) continue;
    for (int k = 0; k < 3; ++k) diff += std::abs(a[p * 3 + k] - b[p * 3 + k]);
    ++n;
  }
  return {diff / std::max<long>(1, 3 * n), static_cast<double>(inter) / std::max<long>(1, uni)};
}

TEST(SynthObjects, AllClassesBuildWithYcbDimensions) {
  // Bounding-box extents (m) of the real objects, approximately; the procedural ones must be within 15 %.
  const std::map<int, Eigen::Vector3f> dims = {
      {1, {0.1024f, 0.1024f, 0.1402f}}, {2, {0.06f, 0.158f, 0.21f}},  {4, {0.067f, 0.067f, 0.1016f}},
      {13, {0.161f, 0.161f, 0.055f}},   {16, {0.085f, 0.085f, 0.2f}}, {21, {0.05f, 0.075f, 0.05f}}};
  for (int c = 1; c <= 21; ++c) {
    const TexturedMesh m = make_ycb_object(c, 256);
    EXPECT_NO_THROW(m.validate("class"));
    const Eigen::AlignedBox3f b = m.bounds();
    EXPECT_LT(b.center().norm(), 1e-5) << "class " << c << " not centred";
    EXPECT_GT(b.diagonal().norm(), 0.03) << c;
    EXPECT_LT(b.diagonal().norm(), 0.4) << c;
    if (dims.count(c)) {
      const Eigen::Vector3f rel = (b.sizes() - dims.at(c)).cwiseQuotient(dims.at(c)).cwiseAbs();
      EXPECT_LT(rel.maxCoeff(), 0.15) << "class " << c << " sizes " << b.sizes().transpose();
    }
  }
  EXPECT_THROW(make_ycb_object(0), kg::Error);
  EXPECT_THROW(make_ycb_object(22), kg::Error);
}

TEST(SynthObjects, SymmetricClassesLookIdenticalUnderTheirSymmetries) {
  for (int c : kg::data::kYcbSymmetricIds) {
    const TexturedMesh m = make_ycb_object(c, 512);
    const auto syms = ycb_object_symmetries(c);
    ASSERT_FALSE(syms.empty()) << c;
    GBuffer g0;
    const auto img0 = render(m, view_pose(), g0);
    for (const auto& S : syms) {
      GBuffer g1;
      const auto img1 = render(m, view_pose() * Eigen::Isometry3f(S.matrix()), g1);
      const auto [diff, iou] = compare(img0, g0, img1, g1);
      EXPECT_GT(iou, 0.98) << "class " << c;
      EXPECT_LT(diff, 0.01) << "class " << c << ": texture not symmetric";
    }
  }
}

TEST(SynthObjects, AsymmetricClassesChangeUnderRotation) {
  // A 180° turn about z makes the classes whose shape shows their orientation look different (silhouette or
  // colour); TextureShowsOrientationWhereTheShapeDoesNot covers the other asymmetric classes.
  for (int c : {10, 11, 14, 15, 17}) {
    const TexturedMesh m = make_ycb_object(c, 512);
    GBuffer g0, g1;
    const auto img0 = render(m, view_pose(), g0);
    const Eigen::Isometry3f S(Eigen::AngleAxisf(3.14159265f, Eigen::Vector3f::UnitZ()));
    const auto img1 = render(m, view_pose() * S, g1);
    const auto [diff, iou] = compare(img0, g0, img1, g1);
    EXPECT_TRUE(diff > 0.03 || iou < 0.95)
        << "class " << c << " looks symmetric: diff " << diff << " iou " << iou;
  }
}

Eigen::Isometry3f turn(float deg, const Eigen::Vector3f& axis) {
  return Eigen::Isometry3f(Eigen::AngleAxisf(deg * 3.14159265f / 180.f, axis));
}

/// Object→camera pose of an object resting on its natural face, seen from `elevation` degrees above the
/// table and `azimuth` degrees about the object's z axis, `dist` metres away (the demo's camera looks down
/// 35–60° from 0.6–1.3 m).
Eigen::Isometry3f table_view(float azimuth, float elevation, float dist) {
  return Eigen::Translation3f(0, 0, dist) * turn(90 + elevation, Eigen::Vector3f::UnitX()) *
         turn(azimuth, Eigen::Vector3f::UnitZ());
}

/// Turns that map the bare procedural SHAPE of asymmetric class c (mesh m) onto itself, so that only the
/// texture tells the poses apart: cans are lathes (any turn about z), the bottles elliptic lathes (180° about
/// z), boxes and the potted-meat can are symmetric under 180° about each axis, and the marker is a lathe
/// along x apart from its 3 mm clip, which also lifts the box centre 1.5 mm above the lathe's axis.
std::vector<Eigen::Isometry3f> bare_shape_symmetries(int c, const TexturedMesh& m) {
  const Eigen::Vector3f x = Eigen::Vector3f::UnitX(), y = Eigen::Vector3f::UnitY(),
                        z = Eigen::Vector3f::UnitZ();
  switch (c) {
    case 1:
    case 4:
    case 6: return {turn(90, z), turn(180, z), turn(270, z)};
    case 5:
    case 12: return {turn(180, z)};
    case 18: {
      // The axis is one barrel radius (half the y extent, which the clip does not reach) above the lowest
      // point.
      const Eigen::AlignedBox3f b = m.bounds();
      const Eigen::Translation3f to_axis(0, 0, b.min().z() + 0.5f * b.sizes().y());
      return {to_axis * turn(90, x) * to_axis.inverse(), to_axis * turn(180, x) * to_axis.inverse(),
              to_axis * turn(270, x) * to_axis.inverse()};
    }
    default: return {turn(180, x), turn(180, y), turn(180, z)};
  }
}

/// How well class c's texture shows a turn of its bare shape: the mean colour difference between renders at P
/// and P·S (S in bare_shape_symmetries) over the pixels both cover, smallest and mean over six views P at the
/// demo's scale (160×120, 0.6–0.8 m, 35° and 55° above the table); and, for scale, the largest difference
/// that shifting P by half a pixel makes.
struct OrientationContrast {
  double min = 1e9, mean = 0, half_pixel = 0;
};

OrientationContrast orientation_contrast(int c, const TexturedMesh& m) {
  const PinholeCamera cam = demo_camera();
  OrientationContrast r;
  int n = 0;
  for (int i = 0; i < 6; ++i) {
    const float dist = 0.6f + 0.04f * static_cast<float>(i);
    const Eigen::Isometry3f P = table_view(15.f + 60.f * static_cast<float>(i), i % 2 ? 55.f : 35.f, dist);
    GBuffer g0, g1;
    const auto img0 = render(m, P, g0, cam);
    const auto shifted =
        render(m, Eigen::Translation3f(0.5f * dist / static_cast<float>(cam.fx), 0, 0) * P, g1, cam);
    r.half_pixel = std::max(r.half_pixel, compare(img0, g0, shifted, g1).first);
    for (const auto& S : bare_shape_symmetries(c, m)) {
      const auto img1 = render(m, P * S, g1, cam);
      const auto [diff, iou] = compare(img0, g0, img1, g1);
      EXPECT_GT(iou, 0.95) << "class " << c << ": the turn should map the bare shape onto itself";
      r.min = std::min(r.min, diff);
      r.mean += diff;
      ++n;
    }
  }
  r.mean /= std::max(1, n);
  return r;
}

TEST(SynthObjects, TextureShowsOrientationWhereTheShapeDoesNot) {
  // The asymmetric classes whose bare shape has a symmetry (cans, boxes, bottles, marker): their orientation
  // is in the texture only. Threshold 0.08 on [0, 1] channels: the symmetric classes differ by < 0.01 under
  // their symmetries, a uniformly coloured box by 0.006 under a half-pixel shift and the textured objects by
  // 0.03–0.08 (printed below), so 0.08 asks a turn to change the colours more than misregistering the object
  // by half a pixel does, e.g. a quarter of its pixels by 0.32. The old textures failed it (0.02–0.03 for the
  // cans, below their half-pixel figure: their detail was finer than a pixel).
  constexpr double kMinContrast = 0.08;
  for (int c : {1, 2, 3, 4, 5, 6, 7, 8, 9, 12, 18}) {
    const OrientationContrast r = orientation_contrast(c, make_ycb_object(c));
    std::printf(
        "class %2d %-20s colour difference under its shape's turns: min %.3f, mean %.3f (half-pixel shift "
        "%.3f)\n",
        c, std::string(kg::data::ycb_class_name(c)).c_str(), r.min, r.mean, r.half_pixel);
    EXPECT_GT(r.min, kMinContrast) << "class " << c << ": a turn of its shape is hard to see in its texture";
  }
}

TEST(SynthRasterizer, DepthAndPerspectiveCorrectUvOnATiltedPlane) {
  // A 1 m square in the object's xy plane, uv = (x + 0.5, y + 0.5), tilted 50° about x, 1.2 m away.
  TexturedMesh q;
  for (int j = 0; j < 2; ++j)
    for (int i = 0; i < 2; ++i) {
      q.positions.emplace_back(i - 0.5f, j - 0.5f, 0.f);
      q.normals.emplace_back(0.f, 0.f, 1.f);
      q.uvs.emplace_back(static_cast<float>(i), static_cast<float>(j));
    }
  q.triangles = {{0, 1, 3}, {0, 3, 2}};
  q.texture = Texture(2, 2);
  Eigen::Isometry3f T = Eigen::Isometry3f::Identity();
  T.linear() = Eigen::AngleAxisf(0.87f, Eigen::Vector3f::UnitX()).toRotationMatrix();
  T.translation() = Eigen::Vector3f(0.05f, 0.02f, 1.2f);
  const PinholeCamera cam = small_camera();
  GBuffer gb;
  rasterize(cam, {{&q, T, 0}}, gb);
  const Eigen::Vector3f n = T.linear() * Eigen::Vector3f::UnitZ();
  const Eigen::Vector3f o = T.translation();
  int checked = 0;
  for (int y = 0; y < cam.height; y += 7)
    for (int x = 0; x < cam.width; x += 7) {
      const int p = y * cam.width + x;
      const Eigen::Vector3f ray(static_cast<float>((x - cam.cx) / cam.fx),
                                static_cast<float>((y - cam.cy) / cam.fy), 1.f);
      const float z = n.dot(o) / n.dot(ray);  // ray-plane intersection depth
      const Eigen::Vector3f local = T.inverse() * (ray * z);
      const bool inside = std::abs(local.x()) < 0.49f && std::abs(local.y()) < 0.49f;
      if (!inside) continue;
      ASSERT_GE(gb.item[p], 0) << x << "," << y;
      EXPECT_NEAR(gb.depth[p], z, 1e-4);
      // Interpolated uv must be the intersection point's uv (affine screen interpolation would be off by cm).
      const auto& f = q.triangles[gb.tri[p]];
      const float w1 = gb.b1[p], w2 = gb.b2[p], w0 = 1 - w1 - w2;
      const Eigen::Vector2f uv = w0 * q.uvs[f[0]] + w1 * q.uvs[f[1]] + w2 * q.uvs[f[2]];
      EXPECT_NEAR(uv.x(), local.x() + 0.5f, 1e-3);
      EXPECT_NEAR(uv.y(), local.y() + 0.5f, 1e-3);
      ++checked;
    }
  EXPECT_GT(checked, 100);
}

TEST(SynthRasterizer, NearestSurfaceWinsAndNearPlaneClips) {
  const TexturedMesh box = make_ycb_object(21, 64);  // 5 × 7.5 × 5 cm
  Eigen::Isometry3f a = Eigen::Isometry3f::Identity(), b = a;
  a.translation() = Eigen::Vector3f(0, 0, 0.5f);
  b.translation() = Eigen::Vector3f(0.01f, 0, 0.8f);
  const PinholeCamera cam = small_camera();
  GBuffer gb;
  rasterize(cam, {{&box, b, 1}, {&box, a, 0}}, gb);
  const int centre =
      static_cast<int>(std::lround(cam.cy)) * cam.width + static_cast<int>(std::lround(cam.cx));
  EXPECT_EQ(gb.item[centre], 1);  // DrawItem index 1 = the near box, drawn second
  EXPECT_NEAR(gb.depth[centre], 0.5f - 0.025f, 1e-4);
  // A box straddling the near plane: only the part beyond it is drawn, nothing nearer than `near`.
  Eigen::Isometry3f c = Eigen::Isometry3f::Identity();
  c.translation() = Eigen::Vector3f(0, 0, 0.03f);
  rasterize(cam, {{&box, c, 0}}, gb, 0.04f);
  float zmin = 1e9f;
  int covered = 0;
  for (size_t p = 0; p < gb.depth.size(); ++p)
    if (gb.item[p] >= 0) {
      zmin = std::min(zmin, gb.depth[p]);
      ++covered;
    }
  EXPECT_GT(covered, 0);
  EXPECT_GE(zmin, 0.04f - 1e-5f);
}

/// A library of the built-in meshes of `classes` (at `resolution`) and 160x120 scene options drawing
/// `objects` of them per sequence.
struct SceneSetup {
  ObjectLibrary lib{};
  SceneOptions opt;
  SceneSetup(std::initializer_list<int> classes, int resolution, int objects) {
    opt.width = 160;
    opt.height = 120;
    opt.K = default_intrinsics(160, 120);
    for (int c : classes) {
      lib[c - 1] = std::make_shared<const TexturedMesh>(make_ycb_object(c, resolution));
      opt.classes.push_back(c);
    }
    opt.objects_per_frame = objects;
  }
};

TEST(SynthScene, ClassesAppearEvenlyInChangingCompany) {
  const SceneSetup setup({1, 4, 6, 11, 12, 15, 18}, 32, 3);
  const ObjectLibrary& lib = setup.lib;
  const SceneOptions& opt = setup.opt;
  std::map<int, int> count;
  std::set<std::pair<int, int>> pairs;
  for (int s = 0; s < 42; ++s) {
    const SceneLayout L = make_layout(lib, opt, 5, s);
    ASSERT_EQ(L.objects.size(), 3u);
    for (const auto& a : L.objects) {
      ++count[a.cls];
      for (const auto& b : L.objects)
        if (a.cls < b.cls) pairs.insert({a.cls, b.cls});
    }
  }
  // 42 scenes x 3 objects over 7 classes: 18 each when perfectly even.
  ASSERT_EQ(count.size(), 7u);
  for (const auto& [cls, n] : count) {
    EXPECT_GE(n, 15) << "class " << cls;
    EXPECT_LE(n, 21) << "class " << cls;
  }
  // Windows of one fixed shuffle would only ever pair classes at most 2 apart in it (14 of the 21 pairs).
  EXPECT_EQ(pairs.size(), 21u) << "every pair of classes should share some scene";
}

TEST(SynthScene, CameraDistanceStaysInTheGivenRange) {
  SceneSetup setup({1, 4, 6, 11, 12, 15, 18}, 32, 3);
  for (const auto& [lo, hi] : {std::pair{0.6, 1.3}, std::pair{0.5, 0.8}}) {
    setup.opt.min_distance = lo;
    setup.opt.max_distance = hi;
    double farthest = 0;
    for (int s = 0; s < 24; ++s) {
      const SceneLayout L = make_layout(setup.lib, setup.opt, 7, s);
      EXPECT_GE(L.dist0, lo) << "sequence " << s;
      EXPECT_LE(L.dist0, hi + 1e-12) << "sequence " << s;
      farthest = std::max(farthest, L.dist0);
    }
    EXPECT_GT(farthest, hi - 0.25) << "the draws should spread over the range";
  }
}

TEST(SynthScene, LayoutsRestOnThePlaneWithoutOverlap) {
  const SceneSetup setup({2, 3, 7, 8, 9, 16, 21}, 64, 6);
  const ObjectLibrary& lib = setup.lib;
  const SceneOptions& opt = setup.opt;
  for (int s = 0; s < 4; ++s) {
    const SceneLayout L = make_layout(lib, opt, 3, s);
    ASSERT_EQ(L.objects.size(), 6u);
    std::vector<Eigen::AlignedBox3d> boxes;
    for (const auto& o : L.objects) {
      double zmin = 1e9;
      Eigen::AlignedBox3d bb;
      for (const auto& p : lib[o.cls - 1]->positions) {
        const Eigen::Vector3d w = o.world_from_object * p.cast<double>();
        zmin = std::min(zmin, w.z());
        bb.extend(w);
      }
      EXPECT_NEAR(zmin, 0.0, 1e-6) << "object not resting on the plane";
      boxes.push_back(bb);
    }
    // Boxes (all rest on a face, so their world boxes are tight up to yaw) must not intersect in volume
    // beyond what the yaw-rotated footprints allow: check vertex containment instead, which is exact.
    for (size_t i = 0; i < L.objects.size(); ++i)
      for (size_t j = 0; j < L.objects.size(); ++j) {
        if (i == j) continue;
        const Eigen::Isometry3d inv = L.objects[j].world_from_object.inverse();
        const Eigen::AlignedBox3f local = lib[L.objects[j].cls - 1]->bounds();
        int inside = 0;
        for (const auto& p : lib[L.objects[i].cls - 1]->positions) {
          const Eigen::Vector3f q = (inv * (L.objects[i].world_from_object * p.cast<double>())).cast<float>();
          inside += local.contains(q);
        }
        EXPECT_EQ(inside, 0) << "objects " << i << " and " << j << " interpenetrate in sequence " << s;
      }
    const auto T = camera_from_world(L, 0);
    const double dist = (T.inverse().translation() - L.target).norm();
    EXPECT_GE(dist, 0.6 - 1e-9);
    EXPECT_LE(dist, 1.3 + 1e-9);
  }
}

}  // namespace

namespace {

TEST(SynthScene, StableRestFacesExcludeTippingPoses) {
  using namespace kg::data::synth;
  const auto box = stable_rest_faces(make_ycb_object(2, 64));
  EXPECT_EQ(box, (std::vector<int>{0, 1, 2, 3, 4, 5}));  // a box stays on any face
  const auto mug = stable_rest_faces(make_ycb_object(14, 64));
  ASSERT_FALSE(mug.empty());
  EXPECT_EQ(mug[0], 0);
  // Face 4 turns +x (the handle side) down: the mug would tip over its handle.
  EXPECT_EQ((rest_rotation(4) * Eigen::Vector3d::UnitX() - Eigen::Vector3d(0, 0, -1)).norm() < 1e-9, true);
  EXPECT_EQ(std::count(mug.begin(), mug.end(), 4), 0);
  EXPECT_THROW(rest_rotation(6), kg::Error);
}

}  // namespace
