/// @file rng.hpp
/// @brief Portable, seedable random numbers for the simulator (hdmap::tools::sim).
///
/// The simulator must give the same bytes for the same seed on every platform and with any number
/// of threads, so it does not use `std::*_distribution` (whose algorithms are implementation-defined)
/// and it never shares a generator between threads:
/// - `Rng` is a sequential SplitMix64 stream, used where the order is fixed (world generation, the
///   per-frame GNSS/attitude processes).
/// - `Hash64` / `HashUniform` / `HashNormal` are counter-based: the value is a pure function of a key
///   (seed, frame, beam, column, purpose), so each LiDAR ray draws its own noise in any thread order.
#pragma once

#include <cmath>
#include <cstdint>

namespace hdmap::tools::sim {

/// SplitMix64 finalizer (Steele, Lea, Flood 2014): a bijective 64-bit mix with full avalanche.
inline constexpr uint64_t Mix64(uint64_t x) {
  x += 0x9E3779B97F4A7C15ull;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ull;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBull;
  return x ^ (x >> 31);
}

/// Hash of a key of up to five words (order matters).
inline constexpr uint64_t Hash64(uint64_t a, uint64_t b = 0, uint64_t c = 0, uint64_t d = 0, uint64_t e = 0) {
  uint64_t h = Mix64(a);
  h = Mix64(h ^ b);
  h = Mix64(h ^ c);
  h = Mix64(h ^ d);
  return Mix64(h ^ e);
}

/// Uniform in [0, 1) from the top 53 bits of a hash.
inline double ToUniform(uint64_t h) { return static_cast<double>(h >> 11) * 0x1.0p-53; }

/// Standard normal from two independent hashes (Box-Muller, cosine branch).
inline double ToNormal(uint64_t h1, uint64_t h2) {
  const double u1 = 1.0 - ToUniform(h1);  // (0, 1]
  const double u2 = ToUniform(h2);
  return std::sqrt(-2.0 * std::log(u1)) * std::cos(2.0 * M_PI * u2);
}

/// Two independent standard normals from two hashes (Box-Muller, both branches).
inline void ToNormalPair(uint64_t h1, uint64_t h2, double* n1, double* n2) {
  const double r = std::sqrt(-2.0 * std::log(1.0 - ToUniform(h1)));
  const double a = 2.0 * M_PI * ToUniform(h2);
  *n1 = r * std::cos(a);
  *n2 = r * std::sin(a);
}

/// A sequential generator: SplitMix64 over a 64-bit counter. Streams with different (seed, stream)
/// are independent for every practical purpose.
class Rng {
 public:
  explicit Rng(uint64_t seed, uint64_t stream = 0) : state_(Hash64(seed, stream, 0x5EEDull)) {}

  uint64_t Next() {
    state_ += 0x9E3779B97F4A7C15ull;
    uint64_t z = state_;
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
  }
  /// Uniform in [0, 1).
  double Uniform() { return ToUniform(Next()); }
  /// Uniform in [lo, hi).
  double Uniform(double lo, double hi) { return lo + (hi - lo) * Uniform(); }
  /// Uniform integer in [lo, hi] (inclusive; lo <= hi).
  int64_t UniformInt(int64_t lo, int64_t hi) {
    const uint64_t span = static_cast<uint64_t>(hi - lo) + 1;
    return lo + static_cast<int64_t>(span == 0 ? Next() : Next() % span);
  }
  /// Standard normal (Box-Muller; one pair of uniforms per call).
  double Normal() {
    const uint64_t a = Next();
    const uint64_t b = Next();
    return ToNormal(a, b);
  }
  bool Bernoulli(double p) { return Uniform() < p; }

 private:
  uint64_t state_;
};

}  // namespace hdmap::tools::sim
