// Texture: an 8-bit RGB image sampled by (u, v), plus the procedural patterns that paint the built-in
// objects. Does not read or write files (dataset_writer.cpp and mesh_io.cpp do).
#pragma once

#include <cstdint>
#include <functional>
#include <vector>

#include <Eigen/Core>

namespace kg::data::synth {

/// RGB colour with channels in [0, 1].
using Rgb = Eigen::Vector3f;

/// Row-major 8-bit RGB texture. Row 0 is the TOP of the image; v = 0 is the BOTTOM (OBJ/OpenGL convention),
/// so texel row = (1 - v) * height.
struct Texture {
  int width = 0;
  int height = 0;
  std::vector<uint8_t> rgb;  // (height, width, 3)
  /// true: u, v wrap around (tiling support planes); false: clamped to [0, 1] (atlases of objects).
  bool repeat = false;

  Texture() = default;
  Texture(int w, int h);
  bool empty() const { return width <= 0 || height <= 0; }
  /// Bilinear sample at (u, v); returns [0, 1] channels.
  Rgb sample(float u, float v) const;
  void set(int x, int y, const Rgb& c);
};

/// A pattern: colour as a function of the tile coordinates (u, v) in [0, 1]^2.
using Painter = std::function<Rgb(float u, float v)>;

/// Paints `painter` into the pixel rectangle [x0, x0 + w) × [y0, y0 + h) of `tex`; the rectangle's
/// (u, v) = (0, 0) is its bottom-left texel.
void paint_rect(Texture& tex, int x0, int y0, int w, int h, const Painter& painter);

/// Smooth deterministic value noise in [0, 1] at (x, y) for lattice seed `seed` (no global state).
float value_noise(float x, float y, uint32_t seed);
/// Fractal sum of `octaves` value-noise layers, in [0, 1].
float fractal_noise(float x, float y, uint32_t seed, int octaves = 4);

/// Colour from hue in [0, 1), saturation and value in [0, 1].
Rgb hsv(float h, float s, float v);

// ---- Patterns used by the built-in objects (ycb_objects.cpp) and the support planes (scene.cpp) ----

/// Uniform colour.
Painter solid(Rgb c);
/// Product label: background colour, a band of `band` colour across v in [v0, v1], and pseudo-text blocks
/// (rows of dark rectangles, placed by `seed`) that make the label asymmetric and SIFT-rich.
Painter label_pattern(Rgb background, Rgb band, float v0, float v1, uint32_t seed);
/// Checkerboard with n × m cells alternating colours a and b.
Painter checker(Rgb a, Rgb b, int n, int m);
/// Brushed metal: grey with fine noise streaks along u.
Painter metal(Rgb base, uint32_t seed);
/// Colour that depends only on v (concentric rings on a lathe, so rotationally symmetric): base colour with
/// `rings` darker bands; when `mirror_v` the profile is symmetric about v = 0.5.
Painter rings_v(Rgb base, Rgb ring, int rings, bool mirror_v);
/// Wood grain for support planes (tiling).
Painter wood(Rgb light, Rgb dark, uint32_t seed);
/// Square floor/table tiles with grout (tiling).
Painter tiles(Rgb tile, Rgb grout, int n);
/// Woven cloth (tiling).
Painter cloth(Rgb a, Rgb b, uint32_t seed);
/// Mottled noise between two colours (tiling when scale is an integer).
Painter mottled(Rgb a, Rgb b, float scale, uint32_t seed);
/// Adds a pseudo-logo (a disc and a bar of colour c) centred at (cu, cv) on top of `base`.
Painter with_logo(Painter base, Rgb c, float cu, float cv, float size);

/// A coarse patch of one colour on a tile: the rectangle [u0, u1] × [v0, v1], or the ellipse inscribed in it
/// when `round`. u0 >= u1 wraps across u = 1, the seam of a lathe (u0 == u1: all the way round). The
/// built-in objects show their orientation with such patches: features a few cm across stay legible at
/// 160×120, where fine detail (pseudo-text cells, noise) only aliases.
struct Block {
  Rgb colour;
  float u0, v0, u1, v1;
  bool round = false;
};
/// `base` with `blocks` painted over it in order (later blocks on top).
Painter with_blocks(Painter base, std::vector<Block> blocks);
/// Pseudo-text for with_blocks(): `lines` bars of `ink` from the top of [u0, u1] × [v0, v1], as tall as the
/// gaps between them, each 55–100 % of the width long (set by `seed`), left-aligned.
std::vector<Block> text_lines(Rgb ink, float u0, float v0, float u1, float v1, int lines, uint32_t seed);
/// Which corner of a tile a corner_block() fills: top-left, top-right, bottom-right, bottom-left.
enum class Corner { tl, tr, br, bl };
/// A square-ish block of colour c covering the fraction `size` of the tile's width and height at corner k.
Block corner_block(Rgb c, Corner k, float size);

}  // namespace kg::data::synth
