// Nonconformity scores and the conformal order statistic (paper, "Prediction Region
// Construction"). Pure array code: it knows nothing of the engine or of files.
#pragma once

#include <cstdint>
#include <vector>

namespace endocp {

// Per-episode max-over-time scores for every predicted agent j and step k:
//   U_{j,k} = max_t ‖Y_{t+k,j} − Ŷ_{t+k|t,j}‖₂   over t with t+k < rows
// and a finite prediction at row t (rows without a decision hold NaN predictions).
// An episode too short for step k has no such t; its U_{j,k} is 0 (no error seen).
//   state:      (rows, N, 4)    only (x, y) are read
//   prediction: (rows, N, H, 2)
//   scores:     (N, H) output
void EpisodeMaxScores(int rows, int num_agents, int horizon, const double* state,
                      const double* prediction, double* scores);

// U_(p), the p-th smallest of `values` (1-based; reordered); +∞ when p > values.size().
// The one order statistic every calibration path uses. Throws for p < 1.
double OrderStatistic(std::vector<double>& values, int64_t p);

// Order statistic U_(p), p = ⌈(K+1)(1−ε)⌉, of K scores (eq. CP_threshold); +∞ when
// p > K. `scores` is reordered. Throws std::invalid_argument for ε ∉ (0, 1).
double ConformalQuantile(std::vector<double>& scores, double epsilon);
// p = ⌈(K+1)(1−ε)⌉ computed without floating-point round-up of exact integers.
int64_t ConformalRank(int64_t k, double epsilon);

}  // namespace endocp
