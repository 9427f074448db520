// Adaptive conformal inference (ACI; Gibbs & Candès 2021, per prediction step as in Dixit et
// al. 2023): one miscoverage level α per cell (predicted agent j, step k), updated online
//   α_{t+1} = α_t + η (ε − err_t),  err_t = 1 if the error observed at t exceeded the radius used,
// and the radius = the (1 − α) empirical quantile of the cell's last `window` errors.
// Not thread-safe: one instance per episode worker. Allocates only in its constructor.
#pragma once

#include <vector>

#include "calibration/conformal.h"
#include "common/bounds.h"

namespace endocp {

struct AciSettings {
  bool enabled = false;        // the radii come from ACI instead of the fixed q
  double epsilon = kDefaultEpsilon;  // target miscoverage ε (calibrate's); also the initial α
  double learning_rate = 0.05; // η
  int window = 50;             // recent errors kept per (j, k)
  double radius_cap = kDefaultRadiusCap;  // radius while α ≤ 0 or nothing is observed (+∞) [m]

  static constexpr Bounds kEpsilonBounds = Bounds::Open(0, 1);
  static constexpr Bounds kLearningRateBounds = Bounds::Above(0);
  static constexpr Bounds kWindowBounds = Bounds::Closed(1, 100000);
  static constexpr Bounds kRadiusCapBounds = Bounds::Above(0);
  void Validate() const;  // throws std::invalid_argument naming the field
};

class AdaptiveConformal {
 public:
  AdaptiveConformal(const AciSettings& settings, int cells);
  void Reset();  // every α = ε, every window empty

  // Cell c observed `error`, against which it had used `radius_used`: updates α and the window.
  void Observe(int c, double error, double radius_used);
  // The radius of cell c now: 0 for α ≥ 1; radius_cap for α ≤ 0 or an empty window (where the
  // quantile would be +∞); else the ⌈(1 − α) n⌉-th smallest of the n errors in the window.
  double Radius(int c);
  double alpha(int c) const { return alpha_[c]; }
  int count(int c) const { return count_[c]; }

 private:
  AciSettings s_;
  int cells_;
  std::vector<double> alpha_;    // (cells)
  std::vector<int> count_;       // (cells) errors held, ≤ window
  std::vector<int> next_;        // (cells) ring position of the next error
  std::vector<double> window_;   // (cells, window)
  std::vector<double> scratch_;  // (window) for the selection
};

}  // namespace endocp
