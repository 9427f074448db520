// Bounds: membership at open and closed ends, the texts --help and messages show, and the
// field a refusal points at.
#include <cmath>
#include <limits>

#include <gtest/gtest.h>

#include "common/bounds.h"

namespace endocp {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kInf = std::numeric_limits<double>::infinity();

TEST(Bounds, EndsAreInsideOnlyWhenClosed) {
  EXPECT_TRUE(Bounds::Closed(1, 30).Contains(1));
  EXPECT_TRUE(Bounds::Closed(1, 30).Contains(30));
  EXPECT_FALSE(Bounds::Closed(1, 30).Contains(0.999));
  EXPECT_FALSE(Bounds::Open(0, 1).Contains(0));
  EXPECT_FALSE(Bounds::Open(0, 1).Contains(1));
  EXPECT_TRUE(Bounds::Open(0, 1).Contains(1e-300));
  EXPECT_TRUE(Bounds::OpenClosed(0, 1).Contains(1));
  EXPECT_FALSE(Bounds::OpenClosed(0, 1).Contains(0));
  EXPECT_TRUE(Bounds::ClosedOpen(0, 1).Contains(0));
  EXPECT_FALSE(Bounds::ClosedOpen(0, 1).Contains(1));
  EXPECT_FALSE(Bounds::Above(0).Contains(0));
  EXPECT_TRUE(Bounds::AtLeast(0).Contains(0));
  EXPECT_TRUE(Bounds::Below(0).Contains(-1e-300));
  EXPECT_FALSE(Bounds::Below(0).Contains(0));
  EXPECT_TRUE(Bounds::AtMost(0).Contains(0));
}

TEST(Bounds, NonFiniteValuesAreNeverInside) {
  for (const Bounds& b : {Bounds{}, Bounds::AtLeast(0), Bounds::AtMost(0), Bounds::Closed(0, 1)}) {
    EXPECT_FALSE(b.Contains(kNaN));
    EXPECT_FALSE(b.Contains(kInf));
    EXPECT_FALSE(b.Contains(-kInf));
  }
}

TEST(Bounds, TextsReadAsWritten) {
  EXPECT_EQ(Bounds::Closed(2, 8).Describe(), "in [2, 8]");
  EXPECT_EQ(Bounds::Closed(2, 8).Expected(), "a value from 2 to 8");
  EXPECT_EQ(Bounds::Closed(0, M_PI).Expected(), "a value from 0 to 3.141592653589793");
  EXPECT_EQ(Bounds::Open(0, 1).Describe(), "in (0, 1)");
  EXPECT_EQ(Bounds::Open(0, 1).Expected(), "a value in (0, 1)");
  EXPECT_EQ(Bounds::OpenClosed(0, 1).Describe(), "in (0, 1]");
  EXPECT_EQ(Bounds::ClosedOpen(0, 0.5).Describe(), "in [0, 0.5)");
  EXPECT_EQ(Bounds::Above(0).Describe(), "> 0");
  EXPECT_EQ(Bounds::Above(0).Expected(), "a value > 0");
  EXPECT_EQ(Bounds::AtLeast(-1).Describe(), ">= -1");
  EXPECT_EQ(Bounds::Below(0).Describe(), "< 0");
  EXPECT_EQ(Bounds::AtMost(1e-6).Describe(), "<= 1e-06");
  EXPECT_EQ(Bounds{}.Describe(), "");
  EXPECT_EQ(Bounds{}.Expected(), "a finite value");
}

struct Settings {
  int horizon = 0;
  double rate = 0.5;
};

TEST(Bounds, RefusalNamesTheFieldAndPointsAtIt) {
  Settings s;
  try {
    RequireIn(s.horizon, Bounds::Closed(1, 30), "Settings.horizon");
    FAIL() << "0 is outside [1, 30]";
  } catch (const InvalidSetting& e) {
    EXPECT_STREQ(e.what(), "Settings.horizon: expected a value from 1 to 30, got 0");
    EXPECT_EQ(e.problem(), "expected a value from 1 to 30, got 0");
    EXPECT_EQ(e.field(), &s.horizon);
  }
  EXPECT_NO_THROW(RequireIn(s.rate, Bounds::Open(0, 1), "Settings.rate"));
  s.rate = 1;
  EXPECT_THROW(RequireIn(s.rate, Bounds::Open(0, 1), "Settings.rate"), std::invalid_argument);
  try {
    RequireField(false, s.rate, "Settings.rate", "must be below the horizon");
    FAIL();
  } catch (const InvalidSetting& e) {
    EXPECT_STREQ(e.what(), "Settings.rate: must be below the horizon");
    EXPECT_EQ(e.field(), &s.rate);
  }
}

}  // namespace
}  // namespace endocp
