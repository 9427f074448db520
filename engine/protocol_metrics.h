// The protocol's measurements (docs/protocol.md, "Metrics"): a test set's evaluation
// (Evaluate, declared in engine/protocol.h), the W₁ distance between two calibration
// score sets, and where a method's stop rule first holds.
#pragma once

#include <vector>

#include "calibration/conformal.h"
#include "engine/protocol.h"

namespace endocp {

// W₁ between two calibration score sets of one method.
struct ScoreDistance {
  std::vector<double> w1;  // (N, H); NaN for agents nobody calibrates against
  double norm = 0;         // max_j ‖w1_j‖₂
};

// W₁ per (calibrated agent, step) between score sets a and b, (K, N, H) each.
ScoreDistance Wasserstein(const std::vector<double>& a_scores, const std::vector<double>& b_scores,
                          int n, int h, const std::vector<int>& calibrated);

// What one calibration set gives: the radii estimate and the rank behind it.
struct Calibration {
  std::vector<double> q_hat;  // (N, H); 0 for agents nobody calibrates against
  ConformalRankChoice rank;
};

// The calibration of a set's episodes: the scores of the `calibrated` agents only,
// (K, M, H), so that the joint mode takes its maximum over them alone; q_hat is 0 for the
// other agents.
Calibration CalibrateSet(const std::vector<EpisodeSummary>& episodes,
                         const std::vector<int>& calibrated, int n, int h,
                         const ConformalSettings& conformal, ScoreMode mode);

// The first row of `m` at which `rule` holds for threshold φ; −1 if none.
int StopIterationOf(const MethodResult& m, StopRule rule, double phi, int n, int h);

}  // namespace endocp
