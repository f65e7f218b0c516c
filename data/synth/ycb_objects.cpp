// Procedural YCB objects: one builder per class, dimensions after the YCB object set (metres, approximate).
#include "data/synth/ycb_objects.h"

#include <array>
#include <cmath>

#include "core/check.h"

namespace kg::data::synth {
namespace {

constexpr float kPi = 3.14159265359f;
constexpr int kSeg = 48;  // lathe segments: a multiple of 4 keeps bounding boxes symmetric

using V2 = Eigen::Vector2f;
using V3 = Eigen::Vector3f;

Rgb rgb(float r, float g, float b) { return {r, g, b}; }

/// Painter for box() tiles: faces +x, -x, +y, -y, +z, -z on a 3×2 grid.
Painter faces6(std::array<Painter, 6> f) {
  return [f](float u, float v) {
    const int col = std::min(2, static_cast<int>(u * 3.f)), row = std::min(1, static_cast<int>(v * 2.f));
    return f[row * 3 + col](u * 3.f - static_cast<float>(col), v * 2.f - static_cast<float>(row));
  };
}

/// Painter for prism() tiles: sides in v [0, 0.5], caps above.
Painter sides_caps(Painter side, Painter cap) {
  return [side, cap](float u, float v) { return v < 0.5f ? side(u, v * 2.f) : cap(u, v); };
}

/// Symmetric bands along one face axis (for the wood block): depends on |t - 0.5| only.
Painter bands(Rgb a, Rgb b, bool along_u) {
  return [a, b, along_u](float u, float v) {
    const float t = std::abs((along_u ? u : v) - 0.5f);
    const float s = 0.5f + 0.5f * std::cos(t * 38.f);
    return Rgb(a * (1.f - 0.6f * s) + b * (0.6f * s));
  };
}

Eigen::Affine3f rot(float deg, const V3& axis) {
  return Eigen::Affine3f(Eigen::AngleAxisf(deg * kPi / 180.f, axis.normalized()));
}

/// Can: labelled wall, metal lid and bottom with a rim.
std::vector<MeshPart> can(float R, float H, Painter label, Rgb metal_colour, uint32_t seed) {
  const float e = std::min(0.004f, H * 0.08f);
  std::vector<MeshPart> parts;
  parts.push_back(lathe({{{R, e}, {R, H - e}}}, kSeg).paint(std::move(label)));
  parts.push_back(lathe({{{R, H - e}, {R * 0.98f, H}, {R * 0.9f, H - 0.003f}, {0, H - 0.003f}}}, kSeg)
                      .paint(metal(metal_colour, seed)));
  parts.push_back(lathe({{{0, 0.002f}, {R * 0.9f, 0.002f}, {R * 0.98f, 0}, {R, e}}}, kSeg)
                      .paint(metal(metal_colour * 0.9f, seed + 1)));
  return parts;
}

MeshPart scaled(MeshPart p, float sx, float sy, float sz) {
  Eigen::Affine3f S = Eigen::Affine3f::Identity();
  S.linear() = V3(sx, sy, sz).asDiagonal();
  return std::move(p.transform(S));
}

/// Clamp (classes 19, 20): every part is symmetric under y -> -y and z -> -z (or comes in such a pair), with
/// uniform colours, so the object is invariant under the 180° rotation about x.
std::vector<MeshPart> clamp(float L, float W, float T, bool extra) {
  const Rgb orange = rgb(0.95f, 0.45f, 0.08f), black = rgb(0.08f, 0.08f, 0.09f);
  std::vector<MeshPart> p;
  p.push_back(box(0.13f * L, W, 0.85f * T).translate(0.43f * L, 0, 0).paint(solid(black)));  // jaw bar
  for (float s : {-1.f, 1.f}) {
    p.push_back(box(0.1f * L, 0.16f * W, T).translate(0.3f * L, s * 0.42f * W, 0).paint(solid(orange)));  // pads
    p.push_back(box(0.68f * L, 0.17f * W, 0.8f * T).translate(-0.06f * L, s * 0.26f * W, 0).paint(solid(orange)));
  }
  p.push_back(cylinder(0.07f * L, -0.5f * T, 0.5f * T, 32).translate(0.05f * L, 0, 0).paint(solid(black)));  // pivot
  p.push_back(box(0.09f * L, 0.7f * W, 0.7f * T).translate(-0.45f * L, 0, 0).paint(solid(black)));        // grip end
  if (extra)
    p.push_back(box(0.06f * L, 0.55f * W, 0.6f * T).translate(-0.2f * L, 0, 0).paint(solid(black)));  // crossbar
  return p;
}

std::vector<MeshPart> build(int id) {
  std::vector<MeshPart> p;
  switch (id) {
    case 1:  // 002_master_chef_can
      return can(0.0512f, 0.1402f, label_pattern(rgb(0.12f, 0.28f, 0.62f), rgb(0.95f, 0.85f, 0.3f), 0.55f, 0.78f, 1),
                 rgb(0.75f, 0.75f, 0.78f), 11);
    case 2: {  // 003_cracker_box: red, yellow band, logo on the front only
      const Rgb red = rgb(0.8f, 0.1f, 0.08f), yellow = rgb(0.98f, 0.85f, 0.15f);
      p.push_back(box(0.060f, 0.158f, 0.210f)
                      .paint(faces6({with_logo(label_pattern(red, yellow, 0.6f, 0.85f, 2), rgb(1, 1, 1), 0.5f, 0.35f, 0.12f),
                                     label_pattern(red, rgb(1, 1, 1), 0.1f, 0.3f, 22), label_pattern(yellow, red, 0.4f, 0.5f, 23),
                                     label_pattern(yellow, red, 0.7f, 0.8f, 24), checker(red, yellow, 6, 2), solid(red * 0.8f)})));
      return p;
    }
    case 3: {  // 004_sugar_box
      const Rgb w = rgb(0.96f, 0.95f, 0.85f), blue = rgb(0.1f, 0.2f, 0.7f), yel = rgb(0.95f, 0.8f, 0.1f);
      p.push_back(box(0.038f, 0.089f, 0.175f)
                      .paint(faces6({with_logo(label_pattern(w, yel, 0.5f, 0.7f, 3), blue, 0.5f, 0.25f, 0.15f),
                                     label_pattern(yel, blue, 0.2f, 0.35f, 31), label_pattern(w, blue, 0.8f, 0.9f, 32),
                                     label_pattern(w, yel, 0.1f, 0.2f, 33), solid(blue), solid(w * 0.9f)})));
      return p;
    }
    case 4:  // 005_tomato_soup_can: red top half, white bottom half
      return can(0.0335f, 0.1016f, label_pattern(rgb(0.95f, 0.95f, 0.93f), rgb(0.8f, 0.08f, 0.1f), 0.5f, 1.0f, 4),
                 rgb(0.8f, 0.78f, 0.7f), 41);
    case 5: {  // 006_mustard_bottle: elliptic yellow bottle, red cap
      const Rgb yel = rgb(0.97f, 0.82f, 0.05f);
      p.push_back(scaled(lathe({{{0, 0}, {0.045f, 0}, {0.048f, 0.01f}, {0.048f, 0.13f}, {0.04f, 0.158f},
                                 {0.02f, 0.17f}, {0.015f, 0.175f}}},
                               kSeg),
                         1.f, 0.6f, 1.f)
                      .paint(with_logo(label_pattern(yel, rgb(0.85f, 0.15f, 0.1f), 0.45f, 0.6f, 5), rgb(0.1f, 0.3f, 0.75f),
                                       0.25f, 0.35f, 0.08f)));
      p.push_back(lathe({{{0.015f, 0.175f}, {0.015f, 0.19f}, {0.004f, 0.205f}, {0, 0.205f}}}, 32)
                      .paint(solid(rgb(0.85f, 0.2f, 0.1f))));
      return p;
    }
    case 6:  // 007_tuna_fish_can
      return can(0.0428f, 0.0335f, label_pattern(rgb(0.95f, 0.8f, 0.2f), rgb(0.1f, 0.35f, 0.75f), 0.3f, 0.7f, 6),
                 rgb(0.7f, 0.72f, 0.75f), 61);
    case 7: {  // 008_pudding_box
      const Rgb br = rgb(0.45f, 0.25f, 0.12f), wh = rgb(0.95f, 0.92f, 0.85f);
      p.push_back(box(0.035f, 0.110f, 0.089f)
                      .paint(faces6({with_logo(label_pattern(br, wh, 0.55f, 0.75f, 7), rgb(0.9f, 0.2f, 0.2f), 0.3f, 0.3f, 0.12f),
                                     label_pattern(wh, br, 0.3f, 0.5f, 71), solid(br), solid(wh), label_pattern(br, wh, 0.4f, 0.6f, 72),
                                     solid(br * 0.8f)})));
      return p;
    }
    case 8: {  // 009_gelatin_box
      const Rgb red = rgb(0.85f, 0.1f, 0.2f), wh = rgb(1, 1, 1);
      p.push_back(box(0.028f, 0.085f, 0.073f)
                      .paint(faces6({with_logo(label_pattern(red, wh, 0.2f, 0.4f, 8), rgb(0.1f, 0.1f, 0.6f), 0.6f, 0.65f, 0.1f),
                                     label_pattern(wh, red, 0.6f, 0.8f, 81), solid(wh), solid(red), checker(red, wh, 4, 2),
                                     solid(red * 0.7f)})));
      return p;
    }
    case 9: {  // 010_potted_meat_can: rounded rectangle can
      const Painter side = label_pattern(rgb(0.15f, 0.3f, 0.7f), rgb(0.95f, 0.85f, 0.2f), 0.3f, 0.55f, 9);
      p.push_back(prism(rounded_rect(0.097f, 0.051f, 0.014f), 0, 0.083f)
                      .paint(sides_caps(side, metal(rgb(0.72f, 0.72f, 0.75f), 91))));
      return p;
    }
    case 10: {  // 011_banana: curved tapering tube lying flat, stem at one end only
      std::vector<V3> path;
      std::vector<float> rad;
      const int n = 40;
      for (int i = 0; i < n; ++i) {
        const float t = static_cast<float>(i) / static_cast<float>(n - 1);
        const float a = (-0.5f + t) * 1.6f;  // arc of 1.6 rad on a 0.12 m circle
        path.emplace_back(0.12f * std::sin(a), 0.12f * (1.f - std::cos(a)), 0.f);
        rad.push_back(t < 0.08f ? 0.0045f : 0.004f + 0.0145f * std::pow(std::max(0.f, std::sin(kPi * (t - 0.08f) / 0.92f)), 0.6f));
      }
      const Rgb yel = rgb(0.95f, 0.85f, 0.2f), brown = rgb(0.35f, 0.25f, 0.1f);
      p.push_back(tube(path, rad, 24, true).paint([=](float u, float v) -> Rgb {
        if (v < 0.08f) return rgb(0.45f, 0.5f, 0.2f);  // stem
        if (v > 0.97f) return rgb(0.1f, 0.08f, 0.05f);  // dark tip
        const float spot = value_noise(u * 12.f, v * 40.f, 10u);
        return spot > 0.8f ? Rgb(brown) : Rgb(yel * (0.9f + 0.1f * std::sin(u * 2.f * kPi)));
      }));
      return p;
    }
    case 11: {  // 019_pitcher_base: blue jug with cavity, handle and spout
      const Rgb blue = rgb(0.15f, 0.35f, 0.78f);
      p.push_back(lathe({{{0, 0}, {0.07f, 0}, {0.072f, 0.01f}, {0.074f, 0.12f}, {0.068f, 0.2f}, {0.062f, 0.235f}},
                         {{0.062f, 0.235f}, {0.058f, 0.235f}},
                         {{0.058f, 0.235f}, {0.064f, 0.2f}, {0.068f, 0.12f}, {0.064f, 0.02f}, {0, 0.02f}}},
                        kSeg)
                      .paint(rings_v(blue, blue * 0.7f, 2, false)));
      std::vector<V3> h;
      std::vector<float> r;
      for (int i = 0; i <= 16; ++i) {
        const float t = kPi * static_cast<float>(i) / 16.f;
        h.emplace_back(0.066f + 0.055f * std::sin(t), 0.f, 0.13f + 0.075f * std::cos(t));
        r.push_back(0.011f);
      }
      p.push_back(tube(h, r, 20, true).paint(solid(blue * 0.85f)));
      p.push_back(prism({{-0.085f, -0.012f}, {-0.06f, -0.025f}, {-0.06f, 0.025f}, {-0.085f, 0.012f}}, 0.205f, 0.232f)
                      .paint(solid(blue * 0.9f)));
      return p;
    }
    case 12: {  // 021_bleach_cleanser: white bottle, blue label, orange cap
      p.push_back(scaled(lathe({{{0, 0}, {0.049f, 0}, {0.051f, 0.01f}, {0.051f, 0.17f}, {0.04f, 0.2f}, {0.017f, 0.215f}}},
                               kSeg),
                         1.f, 0.66f, 1.f)
                      .paint(with_logo(label_pattern(rgb(0.95f, 0.95f, 0.97f), rgb(0.1f, 0.3f, 0.8f), 0.3f, 0.6f, 12),
                                       rgb(0.9f, 0.1f, 0.1f), 0.7f, 0.45f, 0.07f)));
      p.push_back(cylinder(0.017f, 0.215f, 0.25f, 32).paint(checker(rgb(0.95f, 0.45f, 0.1f), rgb(0.85f, 0.35f, 0.05f), 16, 1)));
      return p;
    }
    case 13:  // 024_bowl (symmetric): red plastic bowl; texture depends on the profile coordinate only
      p.push_back(lathe({{{0, 0}, {0.03f, 0}, {0.05f, 0.012f}, {0.068f, 0.03f}, {0.078f, 0.046f}, {0.0805f, 0.055f}},
                         {{0.0805f, 0.055f}, {0.0745f, 0.055f}},
                         {{0.0745f, 0.055f}, {0.072f, 0.045f}, {0.062f, 0.028f}, {0.045f, 0.014f}, {0.025f, 0.0055f}, {0, 0.005f}}},
                        kSeg)
                      .paint(rings_v(rgb(0.8f, 0.12f, 0.1f), rgb(0.55f, 0.05f, 0.05f), 3, false)));
      return p;
    case 14: {  // 025_mug: red mug with cavity, handle and a white logo opposite the handle
      const Rgb red = rgb(0.75f, 0.1f, 0.12f);
      p.push_back(lathe({{{0, 0}, {0.038f, 0}, {0.041f, 0.004f}, {0.041f, 0.081f}},
                         {{0.041f, 0.081f}, {0.037f, 0.081f}},
                         {{0.037f, 0.081f}, {0.037f, 0.008f}, {0, 0.008f}}},
                        kSeg)
                      .paint(with_logo(solid(red), rgb(0.95f, 0.95f, 0.95f), 0.5f, 0.35f, 0.06f)));
      std::vector<V3> h;
      std::vector<float> r;
      for (int i = 0; i <= 16; ++i) {
        const float t = kPi * static_cast<float>(i) / 16.f;
        h.emplace_back(0.037f + 0.03f * std::sin(t), 0.f, 0.042f + 0.026f * std::cos(t));
        r.push_back(0.0055f);
      }
      p.push_back(tube(h, r, 16, true).paint(solid(red * 0.9f)));
      return p;
    }
    case 15: {  // 035_power_drill: motor housing, chuck, grip, battery, trigger
      const Rgb teal = rgb(0.1f, 0.5f, 0.5f), black = rgb(0.07f, 0.07f, 0.08f);
      p.push_back(cylinder(0.03f, -0.06f, 0.07f, 32).transform(Eigen::Affine3f(Eigen::Translation3f(0, 0, 0.15f)) * rot(90, V3::UnitY()))
                      .paint(with_logo(label_pattern(teal, rgb(0.95f, 0.8f, 0.1f), 0.55f, 0.7f, 15), rgb(0.95f, 0.8f, 0.1f), 0.3f, 0.4f, 0.08f)));
      p.push_back(lathe({{{0.016f, 0.07f}, {0.016f, 0.09f}, {0.011f, 0.115f}, {0, 0.115f}}}, 24)
                      .transform(Eigen::Affine3f(Eigen::Translation3f(0, 0, 0.15f)) * rot(90, V3::UnitY()))
                      .paint(metal(rgb(0.3f, 0.3f, 0.32f), 151)));
      p.push_back(prism({{-0.045f, 0.03f}, {-0.012f, 0.03f}, {0.0f, 0.13f}, {-0.05f, 0.13f}}, -0.018f, 0.018f)
                      .transform(rot(90, V3::UnitX()))
                      .paint(sides_caps(cloth(black, teal * 0.5f, 152), solid(black))));
      p.push_back(box(0.095f, 0.062f, 0.035f).translate(-0.03f, 0, 0.0175f)
                      .paint(faces6({solid(black), solid(black), label_pattern(black, teal, 0.4f, 0.6f, 153), solid(black),
                                     checker(black, teal * 0.6f, 2, 4), solid(black)})));
      p.push_back(box(0.012f, 0.012f, 0.022f).translate(0.004f, 0, 0.112f).paint(solid(rgb(0.6f, 0.55f, 0.1f))));
      return p;
    }
    case 16: {  // 036_wood_block (symmetric): bands that depend on |z| only, plain end grain
      const Rgb a = rgb(0.82f, 0.65f, 0.42f), b = rgb(0.62f, 0.45f, 0.26f), endg = rgb(0.7f, 0.55f, 0.35f);
      p.push_back(box(0.085f, 0.085f, 0.2f)
                      .paint(faces6({bands(a, b, false), bands(a, b, false), bands(a, b, true), bands(a, b, true), solid(endg),
                                     solid(endg)})));
      return p;
    }
    case 17: {  // 037_scissors: two blades, two handle loops of different size, lying flat
      const Rgb blue = rgb(0.1f, 0.3f, 0.8f);
      p.push_back(prism({{0, 0.004f}, {0.11f, 0.0005f}, {0.105f, 0.008f}, {0, 0.012f}}, 0.004f, 0.007f)
                      .paint(metal(rgb(0.75f, 0.75f, 0.8f), 171)));
      p.push_back(prism({{0, -0.012f}, {0.105f, -0.008f}, {0.11f, -0.0005f}, {0, -0.004f}}, 0.001f, 0.004f)
                      .paint(metal(rgb(0.7f, 0.7f, 0.75f), 172)));
      p.push_back(box(0.03f, 0.022f, 0.008f).translate(-0.012f, 0, 0.004f).paint(solid(blue * 0.8f)));
      for (int k = 0; k < 2; ++k) {
        std::vector<V3> ring;
        std::vector<float> rr;
        const float cx = k == 0 ? -0.05f : -0.047f, cy = k == 0 ? 0.022f : -0.02f;
        const float ax = k == 0 ? 0.025f : 0.02f, ay = k == 0 ? 0.016f : 0.013f;
        for (int i = 0; i < 28; ++i) {
          const float t = 2.f * kPi * static_cast<float>(i) / 28.f;
          ring.emplace_back(cx + ax * std::cos(t), cy + ay * std::sin(t), 0.004f);
          rr.push_back(0.004f);
        }
        p.push_back(tube(ring, rr, 12, false, true).paint(solid(k == 0 ? blue : Rgb(blue * 0.85f))));
      }
      return p;
    }
    case 18: {  // 040_large_marker: lying along x; black body with a white label on one side, cap with a clip
      const Rgb black = rgb(0.06f, 0.06f, 0.07f);
      p.push_back(lathe({{{0, 0}, {0.0095f, 0}, {0.0095f, 0.105f}}}, 32).transform(rot(90, V3::UnitY()))
                      .paint([=](float u, float v) -> Rgb {
                        if (u > 0.1f && u < 0.4f && v > 0.25f && v < 0.85f)
                          return label_pattern(rgb(0.95f, 0.95f, 0.95f), black, 0.4f, 0.5f, 18)((u - 0.1f) / 0.3f, (v - 0.25f) / 0.6f);
                        return black;
                      }));
      p.push_back(lathe({{{0.0105f, 0.1f}, {0.0105f, 0.125f}, {0.008f, 0.135f}, {0, 0.135f}}}, 32)
                      .transform(rot(90, V3::UnitY()))
                      .paint(solid(black * 1.5f)));
      p.push_back(box(0.022f, 0.004f, 0.003f).translate(0.115f, 0, 0.012f).paint(solid(rgb(0.3f, 0.3f, 0.3f))));
      return p;
    }
    case 19:  // 051_large_clamp (symmetric)
      return clamp(0.165f, 0.12f, 0.036f, false);
    case 20:  // 052_extra_large_clamp (symmetric)
      return clamp(0.205f, 0.17f, 0.036f, true);
    case 21:  // 061_foam_brick (symmetric): plain red foam
      p.push_back(box(0.05f, 0.075f, 0.05f).paint(solid(rgb(0.85f, 0.15f, 0.12f))));
      return p;
    default:
      KG_FAIL("make_ycb_object: class id ", id, " outside 1..21");
  }
}

}  // namespace

TexturedMesh make_ycb_object(int class_id, int atlas_size) {
  KG_CHECK(class_id >= 1 && class_id <= 21, "make_ycb_object: class id ", class_id, " outside 1..21");
  TexturedMesh m = assemble(build(class_id), atlas_size, true);
  m.validate("built-in object " + std::to_string(class_id));
  return m;
}

std::vector<Eigen::Affine3f> ycb_object_symmetries(int class_id) {
  switch (class_id) {
    case 13: return {rot(180, V3::UnitZ())};
    case 16:
    case 21: return {rot(180, V3::UnitZ()), rot(180, V3::UnitX())};
    case 19:
    case 20: return {rot(180, V3::UnitX())};
    default: return {};
  }
}

}  // namespace kg::data::synth
