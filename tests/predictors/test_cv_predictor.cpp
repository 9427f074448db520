#include <gtest/gtest.h>

#include "predictors/predictor.h"

namespace endocp {
namespace {

TEST(ConstantVelocity, ExtrapolatesLastDisplacementExactly) {
  ConstantVelocityPredictor p;
  p.Reset(2, 10);
  JointState js(2, 4);
  // Agent 0 moves along a line at 0.15 m/step in x and −0.05 in y; agent 1 stands still.
  for (int t = 0; t < 4; ++t) {
    js.row(0) << 1.0 + 0.15 * t, 2.0 - 0.05 * t, 0.0, 0.0;
    js.row(1) << -3.0, 4.0, 0.0, 0.0;
    p.Observe(js);
  }
  PredictedTrack out;
  ASSERT_TRUE(p.Predict(0, out));
  for (int k = 1; k <= 10; ++k) {
    EXPECT_NEAR(out(0, k - 1), 1.0 + 0.15 * (3 + k), 1e-12);
    EXPECT_NEAR(out(1, k - 1), 2.0 - 0.05 * (3 + k), 1e-12);
  }
  ASSERT_TRUE(p.Predict(1, out));
  for (int k = 0; k < 10; ++k) {
    EXPECT_EQ(out(0, k), -3.0);
    EXPECT_EQ(out(1, k), 4.0);
  }
}

TEST(ConstantVelocity, FirstStepPredictsStandingStillAndResetForgets) {
  ConstantVelocityPredictor p;
  p.Reset(1, 5);
  JointState js(1, 4);
  js.row(0) << 10.0, 0.0, 0.0, 0.0;
  p.Observe(js);
  js.row(0) << 11.0, 0.0, 0.0, 0.0;
  p.Observe(js);
  p.Reset(1, 5);
  js.row(0) << 0.5, 0.5, 0.0, 2.0;
  p.Observe(js);
  PredictedTrack out;
  ASSERT_TRUE(p.Predict(0, out));
  for (int k = 0; k < 5; ++k) {
    EXPECT_EQ(out(0, k), 0.5);
    EXPECT_EQ(out(1, k), 0.5);
  }
}

TEST(ConstantVelocity, NonFiniteInputIsReported) {
  ConstantVelocityPredictor p;
  p.Reset(1, 3);
  JointState js(1, 4);
  js.row(0) << std::nan(""), 0.0, 0.0, 0.0;
  p.Observe(js);
  PredictedTrack out;
  EXPECT_FALSE(p.Predict(0, out));
}

TEST(PredictorFactory, ParsesNamesAndRejectsUnknown) {
  EXPECT_EQ(ParsePredictorKind("cv"), PredictorKind::kConstantVelocity);
  EXPECT_THROW(ParsePredictorKind("lstm2"), std::invalid_argument);
  EXPECT_EQ(MakePredictor(PredictorSettings{})->Name(), "cv");
  ConstantVelocityPredictor p;
  EXPECT_THROW(p.Reset(0, 10), std::invalid_argument);
  EXPECT_THROW(p.Reset(2, kMaxPredictionHorizon + 1), std::invalid_argument);
}

}  // namespace
}  // namespace endocp
