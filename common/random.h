// Deterministic, platform-independent random numbers: the one generator family every
// library uses. Every episode gets its own stream seeded from (run seed, episode-set id,
// episode index), fault decisions are pure hashes of their coordinates, and the trainer's
// splits and initial weights come from a seeded SplitMix64, so no result depends on which
// thread runs it, when, or on the standard library's distributions.
#pragma once

#include <cstdint>

namespace endocp {

inline constexpr uint64_t kGoldenGamma = 0x9e3779b97f4a7c15ULL;  // 2^64 / φ, odd

// SplitMix64 step (Steele, Lea & Flood): z + γ through the variant-13 finaliser; bijective.
inline uint64_t Mix64(uint64_t z) {
  z += kGoldenGamma;
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  return z ^ (z >> 31);
}

// Mix64 chain over coordinates: Mix64(…Mix64(Mix64(seed) ^ c₁) ^ c₂ … ^ cₙ).
inline uint64_t HashChain(uint64_t seed) { return Mix64(seed); }
template <class... Rest>
uint64_t HashChain(uint64_t seed, uint64_t first, Rest... rest) {
  return HashChain(Mix64(seed) ^ first, static_cast<uint64_t>(rest)...);
}

// The top 53 bits as a double, uniform in [0, 1).
inline double UnitInterval(uint64_t bits) { return static_cast<double>(bits >> 11) * 0x1.0p-53; }

inline uint64_t EpisodeSeed(uint64_t run_seed, uint64_t set_id, uint64_t episode) {
  return HashChain(run_seed, set_id, episode);
}

// SplitMix64 as a generator: the n-th output is Mix64(seed + n·γ).
class SplitMix64 {
 public:
  explicit SplitMix64(uint64_t seed) : s_(seed) {}
  uint64_t Next() {
    const uint64_t out = Mix64(s_);
    s_ += kGoldenGamma;
    return out;
  }
  double Uniform() { return UnitInterval(Next()); }  // [0, 1)
  uint64_t Below(uint64_t n) { return Next() % n; }  // bias < 2^-40 for n < 2^24

 private:
  uint64_t s_;
};

// xoshiro256** (Blackman & Vigna), its state filled by SplitMix64(seed).
class Rng {
 public:
  explicit Rng(uint64_t seed) {
    SplitMix64 fill(seed);
    for (uint64_t& s : s_) s = fill.Next();
  }
  uint64_t NextU64() {
    const uint64_t result = Rotl(s_[1] * 5, 7) * 9;
    const uint64_t t = s_[1] << 17;
    s_[2] ^= s_[0];
    s_[3] ^= s_[1];
    s_[1] ^= s_[2];
    s_[0] ^= s_[3];
    s_[2] ^= t;
    s_[3] = Rotl(s_[3], 45);
    return result;
  }
  double Uniform() { return UnitInterval(NextU64()); }  // [0, 1)
  double Uniform(double lo, double hi) { return lo + (hi - lo) * Uniform(); }

 private:
  static uint64_t Rotl(uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }
  uint64_t s_[4];
};

}  // namespace endocp
