#include <cmath>
#include <set>

#include <gtest/gtest.h>

#include "common/random.h"
#include "engine/scenario.h"

namespace endocp {
namespace {

TEST(Rng, UniformIsInRangeAndSeedsDiffer) {
  Rng a(1), b(2);
  int same = 0;
  double mean = 0;
  for (int i = 0; i < 10000; ++i) {
    const double x = a.Uniform();
    ASSERT_GE(x, 0.0);
    ASSERT_LT(x, 1.0);
    mean += x;
    same += x == b.Uniform();
  }
  EXPECT_NEAR(mean / 10000, 0.5, 0.02);  // 6.9 standard errors
  EXPECT_EQ(same, 0);
  std::set<uint64_t> seeds;
  for (uint64_t s = 0; s < 3; ++s)
    for (uint64_t set = 0; set < 3; ++set)
      for (uint64_t e = 0; e < 50; ++e) seeds.insert(EpisodeSeed(s, set, e));
  EXPECT_EQ(seeds.size(), 3u * 3u * 50u);
}

void CheckInvariants(const ScenarioSettings& s, const Scenario& sc) {
  const double r = s.circle_diameter / 2;
  for (int i = 0; i < s.num_agents; ++i) {
    EXPECT_NEAR(sc.start.col(i).norm(), r, 1e-9);
    EXPECT_NEAR(sc.goal.col(i).norm(), r, 1e-9);
    // Goal within goal_jitter of the diametrically opposite point: angle between start and
    // goal directions is at least π − goal_jitter.
    const double c = sc.start.col(i).dot(sc.goal.col(i)) / (r * r);
    EXPECT_GE(std::acos(std::clamp(c, -1.0, 1.0)), M_PI - s.goal_jitter - 1e-9);
    for (int j = i + 1; j < s.num_agents; ++j) {
      EXPECT_GE((sc.start.col(i) - sc.start.col(j)).norm(), s.min_separation);
      EXPECT_GE((sc.goal.col(i) - sc.goal.col(j)).norm(), s.min_separation);
    }
  }
}

TEST(Scenario, InvariantsHoldForTwoAndThreeAgents) {
  for (int n : {2, 3, 5}) {
    ScenarioSettings s;
    s.num_agents = n;
    s.circle_diameter = n == 2 ? 10.0 : 15.0;
    s.min_separation = 3.0;
    s.Validate();
    for (uint64_t e = 0; e < 300; ++e) {
      Rng rng(EpisodeSeed(5, 0, e));
      CheckInvariants(s, GenerateScenario(s, rng));
    }
  }
}

TEST(Scenario, DeterministicPerSeedAndVariesAcrossSeeds) {
  ScenarioSettings s;
  Rng a(EpisodeSeed(1, 0, 3)), b(EpisodeSeed(1, 0, 3)), c(EpisodeSeed(1, 0, 4));
  const Scenario x = GenerateScenario(s, a), y = GenerateScenario(s, b), z = GenerateScenario(s, c);
  EXPECT_EQ(x.start, y.start);
  EXPECT_EQ(x.goal, y.goal);
  EXPECT_NE(x.start, z.start);
}

TEST(Scenario, StartAnglesAreSpreadAroundTheCircle) {
  // With jitter 0 the N starts form a regular N-gon.
  ScenarioSettings s;
  s.num_agents = 4;
  s.circle_diameter = 12;
  s.start_jitter = 0;
  s.goal_jitter = 0;
  Rng rng(9);
  const Scenario sc = GenerateScenario(s, rng);
  const double side = 12 * std::sin(M_PI / 4);
  for (int i = 0; i < 4; ++i) {
    EXPECT_NEAR((sc.start.col(i) - sc.start.col((i + 1) % 4)).norm(), side, 1e-9);
    EXPECT_NEAR((sc.goal.col(i) + sc.start.col(i)).norm(), 0.0, 1e-9);
  }
}

TEST(Scenario, ImpossibleSettingsAreRejected) {
  ScenarioSettings s;
  s.num_agents = 1;
  EXPECT_THROW(s.Validate(), std::invalid_argument);
  s.num_agents = 3;
  s.circle_diameter = 4;
  s.min_separation = 4;  // side of the triangle is 4·sin(60°) ≈ 3.46 < 4
  EXPECT_THROW(s.Validate(), std::invalid_argument);
}

}  // namespace
}  // namespace endocp
