// The generators against published reference outputs and against their definitions.
#include "common/random.h"

#include <gtest/gtest.h>

#include <cstdint>
#include <set>

namespace endocp {
namespace {

// SplitMix64 seeded with 1234567: the reference sequence of Vigna's splitmix64.c.
TEST(Random, SplitMix64MatchesTheReferenceSequence) {
  SplitMix64 g(1234567);
  const uint64_t expected[] = {6457827717110365317ULL, 3203168211198807973ULL,
                               9817491932198370423ULL, 4593380528125082431ULL,
                               16408922859458223821ULL};
  for (uint64_t e : expected) EXPECT_EQ(g.Next(), e);
}

// Mix64(z) is the SplitMix64 output for state z: the n-th output is Mix64(seed + n·γ).
TEST(Random, SplitMix64IsMix64OfTheCounter) {
  const uint64_t seed = 0xdeadbeefULL;
  SplitMix64 g(seed);
  for (uint64_t n = 0; n < 100; ++n) EXPECT_EQ(g.Next(), Mix64(seed + n * kGoldenGamma));
}

TEST(Random, HashChainIsTheNestedMix) {
  const uint64_t s = 42, a = 7, b = 9, c = 0xffffffffffffffffULL;
  EXPECT_EQ(HashChain(s), Mix64(s));
  EXPECT_EQ(HashChain(s, a), Mix64(Mix64(s) ^ a));
  EXPECT_EQ(HashChain(s, a, b, c), Mix64(Mix64(Mix64(Mix64(s) ^ a) ^ b) ^ c));
  EXPECT_EQ(EpisodeSeed(s, a, b), Mix64(Mix64(Mix64(s) ^ a) ^ b));
  EXPECT_NE(HashChain(s, a, b), HashChain(s, b, a));  // order matters
}

// xoshiro256** by its definition (Blackman & Vigna), state from SplitMix64(seed).
TEST(Random, RngIsXoshiro256StarStarSeededBySplitMix64) {
  const uint64_t seed = 2026;
  SplitMix64 fill(seed);
  uint64_t s[4];
  for (uint64_t& x : s) x = fill.Next();
  auto rotl = [](uint64_t x, int k) { return (x << k) | (x >> (64 - k)); };
  Rng rng(seed);
  for (int i = 0; i < 1000; ++i) {
    const uint64_t want = rotl(s[1] * 5, 7) * 9;
    const uint64_t t = s[1] << 17;
    s[2] ^= s[0];
    s[3] ^= s[1];
    s[1] ^= s[2];
    s[0] ^= s[3];
    s[2] ^= t;
    s[3] = rotl(s[3], 45);
    ASSERT_EQ(rng.NextU64(), want) << "output " << i;
  }
}

TEST(Random, UnitIntervalCoversZeroToBelowOne) {
  EXPECT_EQ(UnitInterval(0), 0.0);
  EXPECT_LT(UnitInterval(~uint64_t{0}), 1.0);
  EXPECT_EQ(UnitInterval(~uint64_t{0}), 1.0 - 0x1.0p-53);
  Rng rng(3);
  double sum = 0;
  const int n = 200000;
  for (int i = 0; i < n; ++i) {
    const double u = rng.Uniform(-2.0, 3.0);
    ASSERT_GE(u, -2.0);
    ASSERT_LT(u, 3.0);
    sum += u;
  }
  // Mean 0.5, sd of the mean 5/sqrt(12 n) ≈ 0.0032: 5 sd.
  EXPECT_NEAR(sum / n, 0.5, 0.016);
}

TEST(Random, BelowStaysBelowAndHitsEveryValue) {
  SplitMix64 g(11);
  std::set<uint64_t> seen;
  for (int i = 0; i < 1000; ++i) {
    const uint64_t v = g.Below(7);
    ASSERT_LT(v, 7u);
    seen.insert(v);
  }
  EXPECT_EQ(seen.size(), 7u);
}

}  // namespace
}  // namespace endocp
