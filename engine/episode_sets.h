// An episode set as the protocol and the CLI make one: the id that seeds its scenarios,
// the description its HDF5 group carries, and the writers through which the protocol
// keeps what it needs of a set in memory (per-episode summaries, a training set's states).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "engine/episode.h"
#include "engine/h5_output.h"
#include "predictors/lstm_trainer.h"

namespace endocp {

// What the protocol's evaluation reads of one episode (docs/protocol.md, "Metrics").
struct EpisodeSummary {
  int8_t status = 0;
  int8_t success = 0;
  std::vector<int8_t> collided;   // (N)
  std::vector<int8_t> reached_goal;
  std::vector<double> nav_time;   // (N)
  std::vector<double> deviation;  // (N)
  std::vector<double> scores;     // (N, H)
  // Of a set with ACI radii (CollectingWriter's keep_aci), else empty:
  std::vector<int8_t> aci_missed;        // (N, H) some error exceeded the radius in use + 1 nm
  std::vector<double> aci_mean_radius;   // (N, H) the radius averaged over decisions [m]
};

// A stable episode-set id from the set's name (FNV-1a), so every set draws its own
// scenarios whatever other sets a run contains.
uint64_t SetId(const std::string& name);

// The HDF5 description of a set run with `settings`: N, H, Δ, q and the agents using q.
EpisodeSetInfo MakeSetInfo(const EpisodeSettings& settings, const std::string& description);

// Forwards every episode to `inner` and keeps its summary (a few hundred bytes) and, with
// keep_states, its states; with keep_aci, the summary has the ACI columns. Append allocates
// and rethrows what `inner` throws.
class CollectingWriter final : public EpisodeSetWriter {
 public:
  CollectingWriter(EpisodeSetWriter& inner, bool keep_states, bool keep_aci = false)
      : inner_(inner), keep_states_(keep_states), keep_aci_(keep_aci) {}
  void Append(const EpisodeRecord& r) override;
  void Finish() override { inner_.Finish(); }
  int64_t num_episodes() const override { return inner_.num_episodes(); }

  std::vector<EpisodeSummary> summaries;  // (episodes)
  std::vector<Trajectory> trajectories;   // (episodes) with keep_states, else empty

 private:
  EpisodeSetWriter& inner_;
  const bool keep_states_;
  const bool keep_aci_;
};

// Writes nothing: the inner writer of a CollectingWriter over a set read back from a file.
class NullSetWriter final : public EpisodeSetWriter {
 public:
  void Append(const EpisodeRecord&) override {}
  void Finish() override {}
  int64_t num_episodes() const override { return 0; }
};

}  // namespace endocp
