// Episodes for training and evaluating predictors: every agent's state per row, served one
// episode at a time through TrajectorySource, so memory is bounded by what the caller keeps.
// engine/training_data.h reads them from `endocp simulate` files.
#pragma once

#include <cstdint>
#include <vector>

namespace endocp {

// One episode: every agent's state per row.
struct Trajectory {
  int num_agents = 0;         // N
  int num_rows = 0;           // rows (steps + 1)
  std::vector<double> state;  // (rows, N, 4): x, y, θ, v
};

class TrajectorySource {
 public:
  virtual ~TrajectorySource() = default;
  virtual int64_t size() const = 0;  // episodes
  virtual double dt() const = 0;     // Δ [s], the same for every episode
  virtual int num_agents(int64_t i) const = 0;
  virtual int num_rows(int64_t i) const = 0;
  // Fills `out` with episode i (reusing its capacity). Called by one thread at a time.
  virtual void Load(int64_t i, Trajectory& out) = 0;
};

// Episodes held in memory (tests, benchmarks, small sets).
class InMemoryTrajectorySource final : public TrajectorySource {
 public:
  // Throws std::invalid_argument if an episode's shape is inconsistent.
  InMemoryTrajectorySource(std::vector<Trajectory> episodes, double dt);
  int64_t size() const override { return static_cast<int64_t>(episodes_.size()); }
  double dt() const override { return dt_; }
  int num_agents(int64_t i) const override { return episodes_.at(i).num_agents; }
  int num_rows(int64_t i) const override { return episodes_.at(i).num_rows; }
  void Load(int64_t i, Trajectory& out) override { out = episodes_.at(i); }

 private:
  std::vector<Trajectory> episodes_;
  double dt_;
};

}  // namespace endocp
