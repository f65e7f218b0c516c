// Generator: the explicit, seeded, copyable, serialisable random source for all of kgpose (no global RNG).
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <string>
#include <utility>

namespace kg {

/// xoshiro256** seeded through splitmix64. Cheap to copy; its whole state is `state()` (4 words plus the
/// cached second normal deviate), so a checkpoint that stores it resumes the exact stream.
///
/// Streams for (seed, epoch, index) tuples come from `Generator::derive(seed, {epoch, index})`, which hashes
/// the tuple; a sample's randomness then depends only on the tuple, not on which thread draws it or in what
/// order (the data loader relies on this for repeatable batches).
class Generator {
 public:
  static constexpr int kStateWords = 6;
  using State = std::array<uint64_t, kStateWords>;

  explicit Generator(uint64_t seed = 0);

  /// A generator for the tuple (seed, keys...), independent of any other tuple's stream.
  static Generator derive(uint64_t seed, std::initializer_list<uint64_t> keys);

  uint64_t next_u64();
  uint32_t next_u32() { return static_cast<uint32_t>(next_u64() >> 32); }
  /// Uniform in [0, 1) with 53 random bits.
  double uniform();
  /// Uniform in [lo, hi).
  double uniform(double lo, double hi) { return lo + (hi - lo) * uniform(); }
  /// Uniform integer in [0, n), unbiased (Lemire's method). n must be > 0.
  uint64_t randint(uint64_t n);
  /// Standard normal deviate (Box-Muller, the pair's second value cached in the state).
  double normal();
  double normal(double mean, double stddev) { return mean + stddev * normal(); }
  bool bernoulli(double p) { return uniform() < p; }

  uint64_t seed() const { return seed_; }
  State state() const;
  void set_state(const State& s);
  /// Text form of state() ("w0 w1 ... w5" in hex) for JSON checkpoints; from_string throws kg::Error on bad
  /// text.
  std::string to_string() const;
  static Generator from_string(const std::string& text);

  bool operator==(const Generator& o) const { return state() == o.state(); }

 private:
  uint64_t s_[4];
  uint64_t seed_ = 0;
  // Cached second Box-Muller value; has_spare_ is stored as a word in the state.
  double spare_ = 0.0;
  bool has_spare_ = false;
};

/// Fisher-Yates shuffle of first..last in place, drawing gen.randint(i) for i = n, n-1, ..., 2 (the draws of
/// randperm, so shuffling 0..n-1 gives randperm(n)). Every shuffle in kgpose goes through here:
/// std::shuffle's use of the generator is implementation-defined, so its results would differ between
/// standard libraries.
template <typename It>
void shuffle(It first, It last, Generator& gen) {
  const auto n = static_cast<uint64_t>(last - first);
  for (uint64_t i = n; i > 1; --i) {
    using std::swap;
    swap(first[static_cast<std::ptrdiff_t>(i - 1)], first[static_cast<std::ptrdiff_t>(gen.randint(i))]);
  }
}

}  // namespace kg
