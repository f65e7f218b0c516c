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

/// Can: labelled wall, metal lid and bottom with a rim. `lid_blocks` are painted over the lid's metal; on
/// the lid v runs from the rim (0) to the centre (1), its flat part from v ≈ 0.2 (radius 0.9 R) on.
std::vector<MeshPart> can(float R, float H, Painter label, Rgb metal_colour, uint32_t seed,
                          std::vector<Block> lid_blocks = {}) {
  const float e = std::min(0.004f, H * 0.08f);
  std::vector<MeshPart> parts;
  parts.push_back(lathe({{{R, e}, {R, H - e}}}, kSeg).paint(std::move(label)));
  parts.push_back(lathe({{{R, H - e}, {R * 0.98f, H}, {R * 0.9f, H - 0.003f}, {0, H - 0.003f}}}, kSeg)
                      .paint(with_blocks(metal(metal_colour, seed), std::move(lid_blocks))));
  parts.push_back(lathe({{{0, 0.002f}, {R * 0.9f, 0.002f}, {R * 0.98f, 0}, {R, e}}}, kSeg)
                      .paint(metal(metal_colour * 0.9f, seed + 1)));
  return parts;
}

// ---- Artwork of the classes whose bare shape has a symmetry (cans, boxes, bottles, marker) ----
// Their orientation shows only in the texture, so each carries coarse blocks a few cm across that no turn of
// the shape maps onto themselves (tests/data/synth/test_synth_objects.cpp, TextureShowsOrientation...).

const Rgb kInkDark = rgb(0.1f, 0.08f, 0.08f), kInkLight = rgb(0.97f, 0.97f, 0.95f);

/// Ink that reads on background `bg`: dark on light colours, white on dark ones.
Rgb ink_on(const Rgb& bg) { return bg.dot(V3(0.3f, 0.59f, 0.11f)) > 0.5f ? kInkDark : kInkLight; }

/// One box face: background `bg`, a big block of colour c in corner k, and two lines of text on the other
/// half. A 180° turn of a box maps each face onto its opposite face as it is or turned in-plane by 180°, and
/// onto itself turned; so opposite faces take corners k and k' with k' neither k nor k turned (tl: tr or bl).
Painter box_face(Rgb bg, Rgb c, Corner k, uint32_t seed, std::vector<Block> extra = {}) {
  const bool top = k == Corner::tl || k == Corner::tr;
  std::vector<Block> b =
      text_lines(ink_on(bg), 0.12f, top ? 0.12f : 0.6f, 0.88f, top ? 0.4f : 0.88f, 2, seed);
  b.push_back(corner_block(c, k, 0.45f));
  b.insert(b.end(), extra.begin(), extra.end());
  return with_blocks(solid(bg), std::move(b));
}

/// Box faces in faces6() order (+x, -x, +y, -y, +z, -z) from (background, corner colour) pairs; the corners
/// follow box_face()'s rule for each opposite pair. `front` is painted over the +x face (a logo).
Painter box_art(const std::array<std::pair<Rgb, Rgb>, 6>& f, uint32_t seed, std::vector<Block> front = {}) {
  constexpr std::array<Corner, 6> k = {Corner::tl, Corner::tr, Corner::bl,
                                       Corner::tl, Corner::tr, Corner::br};
  std::array<Painter, 6> faces;
  for (size_t i = 0; i < 6; ++i) {
    const uint32_t face_seed = seed + static_cast<uint32_t>(i);
    faces[i] = box_face(f[i].first, f[i].second, k[i], face_seed, i == 0 ? front : std::vector<Block>{});
  }
  return faces6(faces);
}

/// Label of a can or bottle wall (u = angle / 2π, v = height): background `bg`, then `blocks`.
Painter wall_art(Rgb bg, std::vector<Block> blocks) { return with_blocks(solid(bg), std::move(blocks)); }

/// Appends b to a.
std::vector<Block> operator+(std::vector<Block> a, const std::vector<Block>& b) {
  a.insert(a.end(), b.begin(), b.end());
  return a;
}

/// 002_master_chef_can (circumference 32 cm, label 13 cm tall): blue; a yellow panel with text, a quarter
/// turn on a red logo, opposite a white panel with text, then a low yellow band and a white seam.
Painter master_chef_label() {
  const Rgb blue = rgb(0.12f, 0.28f, 0.62f), yellow = rgb(0.95f, 0.85f, 0.3f);
  return wall_art(blue, std::vector<Block>{{yellow, 0.f, 0.25f, 0.28f, 0.92f}} +
                            text_lines(blue, 0.03f, 0.4f, 0.25f, 0.8f, 3, 1) +
                            std::vector<Block>{{rgb(0.85f, 0.12f, 0.1f), 0.31f, 0.35f, 0.53f, 0.95f, true},
                                               {kInkLight, 0.56f, 0.05f, 0.8f, 0.6f}} +
                            text_lines(kInkDark, 0.59f, 0.12f, 0.77f, 0.52f, 3, 11) +
                            std::vector<Block>{{yellow, 0.83f, 0.05f, 0.99f, 0.3f},   // low band
                                               {kInkLight, 0.9f, 0.f, 0.93f, 1.f}});  // seam
}

/// Pull ring of an easy-open lid (can()'s lid_blocks): a dark patch about 2 cm across beside the rim at u =
/// 0.
Block pull_ring() { return {rgb(0.15f, 0.15f, 0.17f), 0.94f, 0.25f, 0.1f, 0.62f}; }

/// 005_tomato_soup_can (circumference 21 cm, label 9.4 cm): red over white; a gold medallion and white script
/// on the front, a quarter turn on a white panel of text in the red, then a red panel reaching down into the
/// white, then a dark bar code; an easy-open lid.
Painter tomato_soup_label() {
  const Rgb red = rgb(0.8f, 0.08f, 0.1f), white = rgb(0.95f, 0.95f, 0.93f);
  return wall_art(white, std::vector<Block>{{red, 0.f, 0.5f, 1.f, 1.f},
                                            {rgb(0.88f, 0.68f, 0.15f), 0.03f, 0.28f, 0.22f, 0.72f, true},
                                            {white, 0.28f, 0.56f, 0.46f, 0.92f},
                                            {red, 0.52f, 0.1f, 0.72f, 0.5f},
                                            {kInkDark, 0.78f, 0.08f, 0.94f, 0.42f}} +
                             text_lines(white, 0.02f, 0.78f, 0.24f, 0.94f, 2, 4) +
                             text_lines(kInkDark, 0.3f, 0.62f, 0.44f, 0.86f, 2, 42) +
                             text_lines(white, 0.55f, 0.18f, 0.7f, 0.42f, 2, 41) +
                             text_lines(white, 0.8f, 0.14f, 0.92f, 0.36f, 2, 43));
}

/// 007_tuna_fish_can (circumference 27 cm, label 2.8 cm): yellow with a blue panel over 40 % of the way round
/// and a white logo; the lid, most of what a camera above sees, has a pull ring.
std::vector<MeshPart> tuna_can() {
  const Rgb yellow = rgb(0.95f, 0.8f, 0.2f), blue = rgb(0.1f, 0.35f, 0.75f);
  const Painter label =
      wall_art(yellow, {{blue, 0.f, 0.f, 0.4f, 1.f}, {kInkLight, 0.55f, 0.15f, 0.68f, 0.85f, true}});
  return can(0.0428f, 0.0335f, label, rgb(0.7f, 0.72f, 0.75f), 61, {pull_ring()});
}

/// 010_potted_meat_can side (u runs round the rounded rectangle from the +x end of the -y face: +x end
/// 0.08–0.17, +y face 0.25–0.5, -x end 0.58–0.67, -y face 0.75–1; v = height). The broad faces take corner
/// blocks as box faces do (front top-left, back top-right), the +x end a red block low down.
Painter potted_meat_side() {
  const Rgb blue = rgb(0.15f, 0.3f, 0.7f);
  return wall_art(blue, std::vector<Block>{{rgb(0.95f, 0.85f, 0.2f), 0.25f, 0.5f, 0.37f, 0.95f},
                                           {kInkLight, 0.87f, 0.5f, 0.99f, 0.95f},
                                           {rgb(0.85f, 0.12f, 0.1f), 0.08f, 0.05f, 0.17f, 0.5f}} +
                            text_lines(kInkLight, 0.28f, 0.1f, 0.47f, 0.4f, 2, 9) +
                            text_lines(kInkDark, 0.89f, 0.6f, 0.98f, 0.88f, 2, 91));
}

/// Colours of a bottle_label(): the bottle, the front panel, the back panel, the logo on the front, the seam.
struct BottleColours {
  Rgb bg, panel, back, logo, seam;
};

/// Elliptic bottle label (u = 0.25 is the +y broad face, 0.75 the -y one, 0 and 0.5 the narrow sides; the
/// label spans v0..v1): a panel from the +x side over the front, with a logo and text on it; a back panel
/// with text; a seam down the -x side. A 180° turn about the axis swaps the panels, and the panelled +x side
/// with the seamed -x side.
Painter bottle_label(const BottleColours& c, float v0, float v1, uint32_t seed) {
  const float h = v1 - v0;
  return wall_art(c.bg,
                  std::vector<Block>{{c.panel, 0.95f, v0, 0.37f, v1},
                                     {c.logo, 0.16f, v0 + 0.5f * h, 0.3f, v0 + 0.92f * h, true},
                                     {c.seam, 0.46f, v0, 0.54f, v1},
                                     {c.back, 0.6f, v0 + 0.05f * h, 0.9f, v0 + 0.8f * h}} +
                      text_lines(ink_on(c.panel), 0.1f, v0 + 0.1f * h, 0.34f, v0 + 0.4f * h, 2, seed) +
                      text_lines(ink_on(c.back), 0.63f, v0 + 0.12f * h, 0.87f, v0 + 0.72f * h, 3, seed + 1));
}

/// 040_large_marker barrel (u = angle about the long axis from the side it lies on, 0.25 = +y; v = length):
/// black with a white label with text over the +y side, 40 % of the way round, and a grey band on the -y
/// side.
Painter marker_barrel() {
  const Rgb black = rgb(0.06f, 0.06f, 0.07f);
  return wall_art(black, std::vector<Block>{{kInkLight, 0.05f, 0.25f, 0.45f, 0.85f}} +
                             text_lines(black, 0.12f, 0.4f, 0.38f, 0.7f, 2, 18) +
                             std::vector<Block>{{rgb(0.55f, 0.55f, 0.6f), 0.62f, 0.35f, 0.78f, 0.75f}});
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
    p.push_back(
        box(0.1f * L, 0.16f * W, T).translate(0.3f * L, s * 0.42f * W, 0).paint(solid(orange)));  // pads
    p.push_back(
        box(0.68f * L, 0.17f * W, 0.8f * T).translate(-0.06f * L, s * 0.26f * W, 0).paint(solid(orange)));
  }
  p.push_back(
      cylinder(0.07f * L, -0.5f * T, 0.5f * T, 32).translate(0.05f * L, 0, 0).paint(solid(black)));  // pivot
  p.push_back(
      box(0.09f * L, 0.7f * W, 0.7f * T).translate(-0.45f * L, 0, 0).paint(solid(black)));  // grip end
  if (extra)
    p.push_back(
        box(0.06f * L, 0.55f * W, 0.6f * T).translate(-0.2f * L, 0, 0).paint(solid(black)));  // crossbar
  return p;
}

std::vector<MeshPart> build(int id) {
  std::vector<MeshPart> p;
  switch (id) {
    case 1:  // 002_master_chef_can
      return can(0.0512f, 0.1402f, master_chef_label(), rgb(0.75f, 0.75f, 0.78f), 11);
    case 2: {  // 003_cracker_box: red and yellow, a white logo on the front
      const Rgb red = rgb(0.8f, 0.1f, 0.08f), yellow = rgb(0.98f, 0.85f, 0.15f), white = rgb(1, 1, 1);
      p.push_back(box(0.060f, 0.158f, 0.210f)
                      .paint(box_art({{{red, yellow},
                                       {red, white},
                                       {yellow, red},
                                       {red, yellow},
                                       {yellow, red},
                                       {red * 0.8f, white}}},
                                     2, {{white, 0.06f, 0.62f, 0.36f, 0.94f, true}})));
      return p;
    }
    case 3: {  // 004_sugar_box: white, blue and yellow
      const Rgb w = rgb(0.96f, 0.95f, 0.85f), blue = rgb(0.1f, 0.2f, 0.7f), yel = rgb(0.95f, 0.8f, 0.1f);
      p.push_back(
          box(0.038f, 0.089f, 0.175f)
              .paint(box_art({{{w, blue}, {yel, blue}, {w, yel}, {blue, w}, {blue, yel}, {w * 0.9f, blue}}},
                             3, {{yel, 0.06f, 0.62f, 0.38f, 0.9f, true}})));
      return p;
    }
    case 4:  // 005_tomato_soup_can
      return can(0.0335f, 0.1016f, tomato_soup_label(), rgb(0.8f, 0.78f, 0.7f), 41, {pull_ring()});
    case 5: {  // 006_mustard_bottle: elliptic yellow bottle, red cap
      const Rgb yel = rgb(0.97f, 0.82f, 0.05f),
                red = rgb(0.85f, 0.15f, 0.1f);  // label over the wall (v < 0.75)
      p.push_back(
          scaled(lathe({{{0, 0},
                         {0.045f, 0},
                         {0.048f, 0.01f},
                         {0.048f, 0.13f},
                         {0.04f, 0.158f},
                         {0.02f, 0.17f},
                         {0.015f, 0.175f}}},
                       kSeg),
                 1.f, 0.6f, 1.f)
              .paint(bottle_label({yel, red, kInkLight, rgb(0.1f, 0.3f, 0.75f), red}, 0.26f, 0.9f, 5)));
      p.push_back(lathe({{{0.015f, 0.175f}, {0.015f, 0.19f}, {0.004f, 0.205f}, {0, 0.205f}}}, 32)
                      .paint(solid(rgb(0.85f, 0.2f, 0.1f))));
      return p;
    }
    case 6:  // 007_tuna_fish_can
      return tuna_can();
    case 7: {  // 008_pudding_box: brown and white, a red logo
      const Rgb br = rgb(0.45f, 0.25f, 0.12f), wh = rgb(0.95f, 0.92f, 0.85f), red = rgb(0.9f, 0.2f, 0.2f);
      p.push_back(box(0.035f, 0.110f, 0.089f)
                      .paint(box_art({{{br, wh}, {wh, br}, {br, wh}, {wh, br}, {br, red}, {br * 0.8f, wh}}},
                                     7, {{red, 0.06f, 0.6f, 0.38f, 0.94f, true}})));
      return p;
    }
    case 8: {  // 009_gelatin_box: red and white, a blue logo
      const Rgb red = rgb(0.85f, 0.1f, 0.2f), wh = rgb(1, 1, 1), blue = rgb(0.1f, 0.1f, 0.6f);
      p.push_back(
          box(0.028f, 0.085f, 0.073f)
              .paint(box_art({{{red, wh}, {wh, red}, {red, blue}, {wh, red}, {red, wh}, {red * 0.7f, wh}}}, 8,
                             {{blue, 0.06f, 0.6f, 0.38f, 0.94f, true}})));
      return p;
    }
    case 9: {  // 010_potted_meat_can: rounded rectangle can, a key tab at the +x end of the lid
      const Block tab{rgb(0.15f, 0.15f, 0.17f), 0.33f, 0.6f, 0.48f,
                      0.9f};  // top cap: u = x / 2, v = 0.5 + y / 2
      const Painter lids = with_blocks(metal(rgb(0.72f, 0.72f, 0.75f), 91), {tab});
      p.push_back(
          prism(rounded_rect(0.097f, 0.051f, 0.014f), 0, 0.083f).paint(sides_caps(potted_meat_side(), lids)));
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
        rad.push_back(t < 0.08f
                          ? 0.0045f
                          : 0.004f +
                                0.0145f * std::pow(std::max(0.f, std::sin(kPi * (t - 0.08f) / 0.92f)), 0.6f));
      }
      const Rgb yel = rgb(0.95f, 0.85f, 0.2f), brown = rgb(0.35f, 0.25f, 0.1f);
      p.push_back(tube(path, rad, 24, true).paint([=](float u, float v) -> Rgb {
        if (v < 0.08f) return rgb(0.45f, 0.5f, 0.2f);   // stem
        if (v > 0.97f) return rgb(0.1f, 0.08f, 0.05f);  // dark tip
        const float spot = value_noise(u * 12.f, v * 40.f, 10u);
        return spot > 0.8f ? Rgb(brown) : Rgb(yel * (0.9f + 0.1f * std::sin(u * 2.f * kPi)));
      }));
      return p;
    }
    case 11: {  // 019_pitcher_base: blue jug with cavity, handle and spout
      const Rgb blue = rgb(0.15f, 0.35f, 0.78f);
      p.push_back(
          lathe({{{0, 0}, {0.07f, 0}, {0.072f, 0.01f}, {0.074f, 0.12f}, {0.068f, 0.2f}, {0.062f, 0.235f}},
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
      p.push_back(tube(h, r, 20, true).paint(solid(blue * 0.55f)));  // handle darker than the jug
      p.push_back(
          prism({{-0.085f, -0.012f}, {-0.06f, -0.025f}, {-0.06f, 0.025f}, {-0.085f, 0.012f}}, 0.205f, 0.232f)
              .paint(solid(blue * 0.9f)));
      return p;
    }
    case 12: {  // 021_bleach_cleanser: white bottle, blue label, orange cap
      const Rgb white = rgb(0.95f, 0.95f, 0.97f);
      const BottleColours colours{white, rgb(0.1f, 0.3f, 0.8f), white, rgb(0.9f, 0.1f, 0.1f),
                                  rgb(0.1f, 0.6f, 0.3f)};
      p.push_back(
          scaled(
              lathe(
                  {{{0, 0}, {0.049f, 0}, {0.051f, 0.01f}, {0.051f, 0.17f}, {0.04f, 0.2f}, {0.017f, 0.215f}}},
                  kSeg),
              1.f, 0.66f, 1.f)
              .paint(bottle_label(colours, 0.23f, 0.86f, 12)));  // the wall is v < 0.79
      p.push_back(cylinder(0.017f, 0.215f, 0.25f, 32)
                      .paint(checker(rgb(0.95f, 0.45f, 0.1f), rgb(0.85f, 0.35f, 0.05f), 16, 1)));
      return p;
    }
    case 13:  // 024_bowl (symmetric): red plastic bowl; texture depends on the profile coordinate only
      p.push_back(
          lathe({{{0, 0}, {0.03f, 0}, {0.05f, 0.012f}, {0.068f, 0.03f}, {0.078f, 0.046f}, {0.0805f, 0.055f}},
                 {{0.0805f, 0.055f}, {0.0745f, 0.055f}},
                 {{0.0745f, 0.055f},
                  {0.072f, 0.045f},
                  {0.062f, 0.028f},
                  {0.045f, 0.014f},
                  {0.025f, 0.0055f},
                  {0, 0.005f}}},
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
      p.push_back(tube(h, r, 16, true).paint(solid(red * 0.6f)));  // handle darker than the cup
      return p;
    }
    case 15: {  // 035_power_drill: motor housing, chuck, grip, battery, trigger
      const Rgb teal = rgb(0.1f, 0.5f, 0.5f), black = rgb(0.07f, 0.07f, 0.08f);
      p.push_back(cylinder(0.03f, -0.06f, 0.07f, 32)
                      .transform(Eigen::Affine3f(Eigen::Translation3f(0, 0, 0.15f)) * rot(90, V3::UnitY()))
                      .paint(with_logo(label_pattern(teal, rgb(0.95f, 0.8f, 0.1f), 0.55f, 0.7f, 15),
                                       rgb(0.95f, 0.8f, 0.1f), 0.3f, 0.4f, 0.08f)));
      p.push_back(lathe({{{0.016f, 0.07f}, {0.016f, 0.09f}, {0.011f, 0.115f}, {0, 0.115f}}}, 24)
                      .transform(Eigen::Affine3f(Eigen::Translation3f(0, 0, 0.15f)) * rot(90, V3::UnitY()))
                      .paint(metal(rgb(0.3f, 0.3f, 0.32f), 151)));
      p.push_back(prism({{-0.045f, 0.03f}, {-0.012f, 0.03f}, {0.0f, 0.13f}, {-0.05f, 0.13f}}, -0.018f, 0.018f)
                      .transform(rot(90, V3::UnitX()))
                      .paint(sides_caps(cloth(black, teal * 0.5f, 152), solid(black))));
      p.push_back(box(0.095f, 0.062f, 0.035f)
                      .translate(-0.03f, 0, 0.0175f)
                      .paint(faces6({solid(black), solid(black), label_pattern(black, teal, 0.4f, 0.6f, 153),
                                     solid(black), checker(black, teal * 0.6f, 2, 4), solid(black)})));
      p.push_back(
          box(0.012f, 0.012f, 0.022f).translate(0.004f, 0, 0.112f).paint(solid(rgb(0.6f, 0.55f, 0.1f))));
      return p;
    }
    case 16: {  // 036_wood_block (symmetric): bands that depend on |z| only, plain end grain
      const Rgb a = rgb(0.82f, 0.65f, 0.42f), b = rgb(0.62f, 0.45f, 0.26f), endg = rgb(0.7f, 0.55f, 0.35f);
      p.push_back(box(0.085f, 0.085f, 0.2f)
                      .paint(faces6({bands(a, b, false), bands(a, b, false), bands(a, b, true),
                                     bands(a, b, true), solid(endg), solid(endg)})));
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
    case 18: {  // 040_large_marker: lying along x; black barrel with a label on one side, grey cap with a
                // clip
      const Rgb cap = rgb(0.3f, 0.3f, 0.32f);
      p.push_back(lathe({{{0, 0}, {0.0095f, 0}, {0.0095f, 0.105f}}}, 32)
                      .transform(rot(90, V3::UnitY()))
                      .paint(marker_barrel()));
      p.push_back(lathe({{{0.0105f, 0.1f}, {0.0105f, 0.125f}, {0.008f, 0.135f}, {0, 0.135f}}}, 32)
                      .transform(rot(90, V3::UnitY()))
                      .paint(solid(cap)));
      p.push_back(box(0.022f, 0.004f, 0.003f).translate(0.115f, 0, 0.012f).paint(solid(cap)));
      return p;
    }
    case 19:  // 051_large_clamp (symmetric)
      return clamp(0.165f, 0.12f, 0.036f, false);
    case 20:  // 052_extra_large_clamp (symmetric)
      return clamp(0.205f, 0.17f, 0.036f, true);
    case 21:  // 061_foam_brick (symmetric): plain red foam
      p.push_back(box(0.05f, 0.075f, 0.05f).paint(solid(rgb(0.85f, 0.15f, 0.12f))));
      return p;
    default: KG_FAIL("make_ycb_object: class id ", id, " outside 1..21");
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
