// ACI's per-(j, k) update against the plain reference of tests/aci_reference.h, and its
// quantile against a brute-force sort.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "calibration/adaptive_conformal.h"
#include "tests/aci_reference.h"

namespace endocp {
namespace {

// A fixed error sequence: uniform-ish values from a 64-bit LCG, with bursts of large errors
// (a distribution shift) so that α both falls and rises.
std::vector<double> Errors(int count, uint64_t seed) {
  std::vector<double> e;
  uint64_t x = seed;
  for (int t = 0; t < count; ++t) {
    x = x * 6364136223846793005ULL + 1442695040888963407ULL;
    const double u = static_cast<double>(x >> 11) / 9007199254740992.0;
    e.push_back((t / 40) % 3 == 1 ? 2.0 + 3.0 * u : u);
  }
  return e;
}

TEST(AdaptiveConformal, UpdateAndRadiiEqualThePlainReference) {
  for (const auto& [eta, window] : {std::pair{0.05, 20}, std::pair{0.2, 7}, std::pair{0.01, 500}}) {
    AciSettings s;
    s.enabled = true;
    s.epsilon = 0.1;
    s.learning_rate = eta;
    s.window = window;
    s.radius_cap = 4.0;
    AdaptiveConformal aci(s, 3);
    std::vector<test::AciReferenceCell> ref(3, test::AciReferenceCell(0.1, eta, window, 4.0));
    bool saw_cap = false, saw_quantile = false;
    for (int c = 0; c < 3; ++c) {
      const std::vector<double> errors = Errors(300, 17 + c);
      for (double e : errors) {
        const double r = aci.Radius(c);
        ASSERT_EQ(r, ref[c].Radius()) << "eta " << eta << " window " << window;
        aci.Observe(c, e, r);
        ref[c].Observe(e, r);
        ASSERT_EQ(aci.alpha(c), ref[c].alpha);
        saw_cap = saw_cap || r == 4.0;
        saw_quantile = saw_quantile || (r > 0 && r < 4.0);
      }
    }
    EXPECT_TRUE(saw_quantile);
    if (eta >= 0.2) {
      EXPECT_TRUE(saw_cap) << "a burst drives α below 0";
    }
  }
}

TEST(AdaptiveConformal, QuantileIsTheSortedWindowEntry) {
  AciSettings s;
  s.epsilon = 0.25;
  s.learning_rate = 1e-9;  // α stays ≈ ε
  s.window = 8;
  AdaptiveConformal aci(s, 1);
  const std::vector<double> e = {5, 1, 7, 3, 8, 2, 6, 4, 0.5, 9};
  for (double x : e) aci.Observe(0, x, 100.0);  // all covered: α grows by 10 η ε
  // The last 8 errors sorted: 0.5 2 3 4 6 7 8 9; ⌈(1 − α) 8⌉ = 6 for α slightly above 0.25.
  std::vector<double> last(e.end() - 8, e.end());
  std::sort(last.begin(), last.end());
  EXPECT_EQ(aci.count(0), 8);
  EXPECT_EQ(aci.Radius(0), last[5]);
}

TEST(AdaptiveConformal, EdgesOfAlpha) {
  AciSettings s;
  s.epsilon = 0.5;
  s.learning_rate = 1.0;
  s.window = 4;
  s.radius_cap = 3.0;
  AdaptiveConformal aci(s, 1);
  EXPECT_EQ(aci.Radius(0), 3.0) << "nothing observed yet: the cap";
  aci.Observe(0, 1.0, 0.0);  // missed: α = 0.5 + (0.5 − 1) = 0
  EXPECT_EQ(aci.alpha(0), 0.0);
  EXPECT_EQ(aci.Radius(0), 3.0) << "α ≤ 0: the cap";
  aci.Observe(0, 1.0, 5.0);  // covered: α = 0.5
  aci.Observe(0, 1.0, 5.0);  // α = 1
  EXPECT_EQ(aci.Radius(0), 0.0) << "α ≥ 1: radius 0";
  aci.Reset();
  EXPECT_EQ(aci.alpha(0), 0.5);
  EXPECT_EQ(aci.count(0), 0);
}

TEST(AdaptiveConformal, BadSettingsNameTheField) {
  auto message = [](AciSettings s) {
    try {
      AdaptiveConformal aci(s, 1);
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  AciSettings s;
  s.window = 0;
  EXPECT_NE(message(s).find("window"), std::string::npos);
  s = AciSettings{};
  s.learning_rate = 0;
  EXPECT_NE(message(s).find("learning_rate"), std::string::npos);
  s = AciSettings{};
  s.epsilon = 1;
  EXPECT_NE(message(s).find("epsilon"), std::string::npos);
}

}  // namespace
}  // namespace endocp
