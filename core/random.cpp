// Generator: xoshiro256** (Blackman & Vigna) with splitmix64 seeding; Box-Muller normals.
#include "core/random.h"

#include <bit>
#include <cmath>
#include <cstring>
#include <sstream>

#include "core/check.h"

namespace kg {
namespace {

uint64_t splitmix64(uint64_t& x) {
  uint64_t z = (x += 0x9E3779B97F4A7C15ull);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}

uint64_t rotl(uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }

}  // namespace

Generator::Generator(uint64_t seed) : seed_(seed) {
  uint64_t x = seed;
  for (auto& w : s_) w = splitmix64(x);
}

Generator Generator::derive(uint64_t seed, std::initializer_list<uint64_t> keys) {
  uint64_t h = seed ^ 0x6A09E667F3BCC909ull;
  uint64_t x = h;
  h = splitmix64(x);
  for (uint64_t k : keys) {
    x = h ^ (k + 0x9E3779B97F4A7C15ull + (h << 6) + (h >> 2));
    h = splitmix64(x);
  }
  Generator g(h);
  g.seed_ = seed;
  return g;
}

uint64_t Generator::next_u64() {
  const uint64_t result = rotl(s_[1] * 5, 7) * 9;
  const uint64_t t = s_[1] << 17;
  s_[2] ^= s_[0];
  s_[3] ^= s_[1];
  s_[1] ^= s_[2];
  s_[0] ^= s_[3];
  s_[2] ^= t;
  s_[3] = rotl(s_[3], 45);
  return result;
}

double Generator::uniform() { return static_cast<double>(next_u64() >> 11) * 0x1.0p-53; }

uint64_t Generator::randint(uint64_t n) {
  KG_CHECK(n > 0, "Generator::randint: n must be > 0");
  // Lemire's nearly-divisionless unbiased bounded integer.
  __uint128_t m = static_cast<__uint128_t>(next_u64()) * n;
  uint64_t l = static_cast<uint64_t>(m);
  if (l < n) {
    const uint64_t t = (0 - n) % n;
    while (l < t) {
      m = static_cast<__uint128_t>(next_u64()) * n;
      l = static_cast<uint64_t>(m);
    }
  }
  return static_cast<uint64_t>(m >> 64);
}

double Generator::normal() {
  if (has_spare_) {
    has_spare_ = false;
    return spare_;
  }
  double u1 = uniform();
  while (u1 <= 0.0) u1 = uniform();
  const double u2 = uniform();
  const double r = std::sqrt(-2.0 * std::log(u1));
  const double a = 2.0 * M_PI * u2;
  spare_ = r * std::sin(a);
  has_spare_ = true;
  return r * std::cos(a);
}

Generator::State Generator::state() const {
  return {s_[0],
          s_[1],
          s_[2],
          s_[3],
          has_spare_ ? std::bit_cast<uint64_t>(spare_) : 0ull,
          has_spare_ ? 1ull : 0ull};
}

void Generator::set_state(const State& st) {
  for (int i = 0; i < 4; ++i) s_[i] = st[i];
  has_spare_ = st[5] != 0;
  spare_ = has_spare_ ? std::bit_cast<double>(st[4]) : 0.0;
}

std::string Generator::to_string() const {
  std::ostringstream os;
  os << std::hex;
  const State st = state();
  for (int i = 0; i < kStateWords; ++i) os << (i ? " " : "") << st[i];
  os << " seed:" << seed_;
  return os.str();
}

Generator Generator::from_string(const std::string& text) {
  std::istringstream is(text);
  State st{};
  for (auto& w : st) {
    KG_CHECK(static_cast<bool>(is >> std::hex >> w), "Generator::from_string: expected ", kStateWords,
             " hex words, got '", text, "'");
  }
  Generator g;
  std::string tail;
  if (is >> tail && tail.rfind("seed:", 0) == 0) g.seed_ = std::stoull(tail.substr(5), nullptr, 16);
  g.set_state(st);
  return g;
}

}  // namespace kg
