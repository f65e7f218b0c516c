// Texture sampling and the procedural patterns (value noise, labels, blocks, rings, wood, tiles, cloth).
#include "data/synth/texture.h"

#include <algorithm>
#include <cmath>

#include "core/check.h"

namespace kg::data::synth {
namespace {

uint32_t hash3(int32_t x, int32_t y, uint32_t seed) {
  uint32_t h = seed * 0x9E3779B1u;
  h ^= static_cast<uint32_t>(x) * 0x85EBCA77u;
  h = (h << 13) | (h >> 19);
  h ^= static_cast<uint32_t>(y) * 0xC2B2AE3Du;
  h ^= h >> 16;
  h *= 0x7FEB352Du;
  h ^= h >> 15;
  h *= 0x846CA68Bu;
  h ^= h >> 16;
  return h;
}

float lattice(int32_t x, int32_t y, uint32_t seed, int period) {
  if (period > 0) {
    x = ((x % period) + period) % period;
    y = ((y % period) + period) % period;
  }
  return static_cast<float>(hash3(x, y, seed) & 0xFFFFFF) / static_cast<float>(0xFFFFFF);
}

// Value noise whose lattice repeats every `period` cells (0 = no repeat), so tiling textures stay seamless.
float periodic_noise(float x, float y, uint32_t seed, int period) {
  const float fx = std::floor(x), fy = std::floor(y);
  const int32_t ix = static_cast<int32_t>(fx), iy = static_cast<int32_t>(fy);
  float tx = x - fx, ty = y - fy;
  tx = tx * tx * (3.f - 2.f * tx);
  ty = ty * ty * (3.f - 2.f * ty);
  const float a = lattice(ix, iy, seed, period), b = lattice(ix + 1, iy, seed, period);
  const float c = lattice(ix, iy + 1, seed, period), d = lattice(ix + 1, iy + 1, seed, period);
  return (a + (b - a) * tx) + ((c + (d - c) * tx) - (a + (b - a) * tx)) * ty;
}

float periodic_fractal(float x, float y, uint32_t seed, int period, int octaves) {
  float sum = 0.f, amp = 0.5f, norm = 0.f;
  for (int o = 0; o < octaves; ++o) {
    sum += amp * periodic_noise(x, y, seed + static_cast<uint32_t>(o) * 101u, period);
    norm += amp;
    x *= 2.f;
    y *= 2.f;
    period *= 2;
    amp *= 0.5f;
  }
  return sum / norm;
}

float frac(float x) { return x - std::floor(x); }

}  // namespace

Texture::Texture(int w, int h) : width(w), height(h), rgb(static_cast<size_t>(w) * h * 3, 0) {
  KG_CHECK(w > 0 && h > 0, "Texture: expected a positive size, got ", w, "x", h);
}

void Texture::set(int x, int y, const Rgb& c) {
  uint8_t* p = &rgb[(static_cast<size_t>(y) * width + x) * 3];
  for (int k = 0; k < 3; ++k) p[k] = static_cast<uint8_t>(std::lround(std::clamp(c[k], 0.f, 1.f) * 255.f));
}

Rgb Texture::sample(float u, float v) const {
  if (repeat) {
    u = frac(u);
    v = frac(v);
  } else {
    u = std::clamp(u, 0.f, 1.f);
    v = std::clamp(v, 0.f, 1.f);
  }
  // Texel centres at (i + 0.5) / width.
  const float x = u * static_cast<float>(width) - 0.5f;
  const float y = (1.f - v) * static_cast<float>(height) - 0.5f;
  const float fx = std::floor(x), fy = std::floor(y);
  const float tx = x - fx, ty = y - fy;
  auto wrap = [&](int i, int n) {
    if (repeat) return ((i % n) + n) % n;
    return std::clamp(i, 0, n - 1);
  };
  const int x0 = wrap(static_cast<int>(fx), width), x1 = wrap(static_cast<int>(fx) + 1, width);
  const int y0 = wrap(static_cast<int>(fy), height), y1 = wrap(static_cast<int>(fy) + 1, height);
  auto at = [&](int xx, int yy) {
    const uint8_t* p = &rgb[(static_cast<size_t>(yy) * width + xx) * 3];
    return Rgb(p[0], p[1], p[2]);
  };
  const Rgb top = at(x0, y0) * (1.f - tx) + at(x1, y0) * tx;
  const Rgb bot = at(x0, y1) * (1.f - tx) + at(x1, y1) * tx;
  return (top * (1.f - ty) + bot * ty) / 255.f;
}

void paint_rect(Texture& tex, int x0, int y0, int w, int h, const Painter& painter) {
  KG_CHECK(x0 >= 0 && y0 >= 0 && x0 + w <= tex.width && y0 + h <= tex.height && w > 0 && h > 0,
           "paint_rect: rectangle outside the texture");
  for (int y = 0; y < h; ++y) {
    const float v = 1.f - (static_cast<float>(y) + 0.5f) / static_cast<float>(h);
    for (int x = 0; x < w; ++x) {
      const float u = (static_cast<float>(x) + 0.5f) / static_cast<float>(w);
      tex.set(x0 + x, y0 + y, painter(u, v));
    }
  }
}

float value_noise(float x, float y, uint32_t seed) { return periodic_noise(x, y, seed, 0); }

float fractal_noise(float x, float y, uint32_t seed, int octaves) {
  return periodic_fractal(x, y, seed, 0, octaves);
}

Rgb hsv(float h, float s, float v) {
  h = frac(h) * 6.f;
  const int i = static_cast<int>(h);
  const float f = h - static_cast<float>(i);
  const float p = v * (1 - s), q = v * (1 - s * f), t = v * (1 - s * (1 - f));
  switch (i) {
    case 0: return {v, t, p};
    case 1: return {q, v, p};
    case 2: return {p, v, t};
    case 3: return {p, q, v};
    case 4: return {t, p, v};
    default: return {v, p, q};
  }
}

Painter solid(Rgb c) {
  return [c](float, float) { return c; };
}

Painter label_pattern(Rgb background, Rgb band, float v0, float v1, uint32_t seed) {
  return [=](float u, float v) -> Rgb {
    Rgb c = (v >= v0 && v <= v1) ? band : background;
    // Pseudo-text: 6 rows × 10 cells; each cell holds a dark block or not, chosen by hash, so every label
    // differs and no rotation of it repeats.
    const int row = static_cast<int>(v * 12.f), col = static_cast<int>(u * 20.f);
    if (row >= 2 && row <= 9 && (row % 2 == 0)) {
      const float cu = u * 20.f - static_cast<float>(col), cv = v * 12.f - static_cast<float>(row);
      if ((hash3(col, row, seed) & 3u) != 0 && cu > 0.1f && cu < 0.9f && cv > 0.2f && cv < 0.8f)
        c = c * 0.25f;
    }
    // A large asymmetric stripe so the label has a unique "front".
    if (u > 0.15f && u < 0.35f && v > 0.15f && v < 0.3f) c = Rgb(1.f, 1.f, 1.f) - c * 0.5f;
    return c;
  };
}

Painter checker(Rgb a, Rgb b, int n, int m) {
  return [=](float u, float v) {
    const int i = static_cast<int>(u * static_cast<float>(n)),
              j = static_cast<int>(v * static_cast<float>(m));
    return ((i + j) % 2 == 0) ? a : b;
  };
}

Painter metal(Rgb base, uint32_t seed) {
  return [=](float u, float v) {
    const float streak = periodic_noise(u * 4.f, v * 200.f, seed, 0);
    return Rgb(base * (0.85f + 0.3f * streak));
  };
}

Painter rings_v(Rgb base, Rgb ring, int rings, bool mirror_v) {
  return [=](float, float v) {
    const float t = mirror_v ? std::abs(v - 0.5f) * 2.f : v;
    const float s = 0.5f + 0.5f * std::cos(t * static_cast<float>(rings) * 6.2831853f);
    return Rgb(base * (1.f - s * s * s * s) + ring * (s * s * s * s));
  };
}

Painter wood(Rgb light, Rgb dark, uint32_t seed) {
  return [=](float u, float v) {
    const float n = periodic_fractal(u * 4.f, v * 4.f, seed, 4, 3);
    const float grain = 0.5f + 0.5f * std::sin((u * 24.f + 3.f * n) * 6.2831853f);
    const float t = 0.6f * grain + 0.4f * periodic_fractal(u * 32.f, v * 2.f, seed + 7, 2, 2);
    return Rgb(light * (1.f - t) + dark * t);
  };
}

Painter tiles(Rgb tile, Rgb grout, int n) {
  return [=](float u, float v) {
    const float fu = frac(u * static_cast<float>(n)), fv = frac(v * static_cast<float>(n));
    if (fu < 0.04f || fv < 0.04f) return grout;
    const int i = static_cast<int>(u * static_cast<float>(n)),
              j = static_cast<int>(v * static_cast<float>(n));
    const float shade = 0.9f + 0.2f * static_cast<float>(hash3(i, j, 17u) & 255u) / 255.f;
    return Rgb(tile * shade);
  };
}

Painter cloth(Rgb a, Rgb b, uint32_t seed) {
  return [=](float u, float v) {
    const float wu = 0.5f + 0.5f * std::sin(u * 64.f * 6.2831853f);
    const float wv = 0.5f + 0.5f * std::sin(v * 64.f * 6.2831853f);
    const float n = periodic_fractal(u * 8.f, v * 8.f, seed, 8, 3);
    const float t = std::clamp(0.5f * (wu * wv) + 0.5f * n, 0.f, 1.f);
    return Rgb(a * (1.f - t) + b * t);
  };
}

Painter mottled(Rgb a, Rgb b, float scale, uint32_t seed) {
  const int period = std::max(1, static_cast<int>(std::lround(scale)));
  return [=](float u, float v) {
    const float t = periodic_fractal(u * scale, v * scale, seed, period, 4);
    return Rgb(a * (1.f - t) + b * t);
  };
}

Painter with_logo(Painter base, Rgb c, float cu, float cv, float size) {
  return [=](float u, float v) {
    const float du = u - cu, dv = v - cv;
    if (du * du + dv * dv < size * size) return c;
    if (du > size && du < 3.f * size && std::abs(dv) < 0.35f * size) return c;
    return base(u, v);
  };
}

Painter with_blocks(Painter base, std::vector<Block> blocks) {
  return [base = std::move(base), blocks = std::move(blocks)](float u, float v) {
    for (auto b = blocks.rbegin(); b != blocks.rend(); ++b) {
      // Width and offset measured from u0, across the wrap at u = 1 when u0 >= u1.
      const float w = b->u1 > b->u0 ? b->u1 - b->u0 : b->u1 - b->u0 + 1.f, du = frac(u - b->u0);
      if (v < b->v0 || v > b->v1 || du > w) continue;
      if (!b->round) return b->colour;
      const float x = 2.f * du / w - 1.f, y = 2.f * (v - b->v0) / (b->v1 - b->v0) - 1.f;
      if (x * x + y * y <= 1.f) return b->colour;
    }
    return base(u, v);
  };
}

std::vector<Block> text_lines(Rgb ink, float u0, float v0, float u1, float v1, int lines, uint32_t seed) {
  std::vector<Block> out;
  const float h = (v1 - v0) / static_cast<float>(2 * lines - 1);
  for (int i = 0; i < lines; ++i) {
    const float len = 0.55f + 0.45f * static_cast<float>(hash3(i, 0, seed) & 255u) / 255.f;
    const float top = v1 - 2.f * h * static_cast<float>(i);
    out.push_back({ink, u0, top - h, u0 + len * (u1 - u0), top});
  }
  return out;
}

Block corner_block(Rgb c, Corner k, float size) {
  const bool left = k == Corner::tl || k == Corner::bl, top = k == Corner::tl || k == Corner::tr;
  return {c, left ? 0.f : 1.f - size, top ? 1.f - size : 0.f, left ? size : 1.f, top ? 1.f : size};
}

}  // namespace kg::data::synth
