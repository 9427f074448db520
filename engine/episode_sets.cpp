#include "engine/episode_sets.h"

#include <utility>

namespace endocp {

uint64_t SetId(const std::string& name) {
  uint64_t h = 1469598103934665603ull;
  for (unsigned char c : name) h = (h ^ c) * 1099511628211ull;
  return h;
}

EpisodeSetInfo MakeSetInfo(const EpisodeSettings& settings, const std::string& description) {
  EpisodeSetInfo info;
  info.num_agents = settings.num_agents();
  info.horizon = settings.horizon();
  info.dt = settings.mpc.model.dt;
  info.q = settings.Radii();
  for (int i = 0; i < settings.num_agents(); ++i) info.uses_cp.push_back(settings.UsesCp(i) ? 1 : 0);
  info.description = description;
  info.aci = settings.aci.enabled;
  return info;
}

void CollectingWriter::Append(const EpisodeRecord& r) {
  inner_.Append(r);
  const size_t n = static_cast<size_t>(r.num_agents), nh = n * r.horizon;
  EpisodeSummary s;
  s.status = static_cast<int8_t>(r.status);
  s.success = r.success;
  s.collided.assign(r.collided.begin(), r.collided.begin() + n);
  s.reached_goal.assign(r.reached_goal.begin(), r.reached_goal.begin() + n);
  s.nav_time.assign(r.nav_time.begin(), r.nav_time.begin() + n);
  s.deviation.assign(r.deviation.begin(), r.deviation.begin() + n);
  s.scores.assign(r.scores.begin(), r.scores.begin() + nh);
  if (keep_aci_) {
    s.aci_missed.assign(r.missed.begin(), r.missed.begin() + nh);
    s.aci_mean_radius.assign(r.mean_radius.begin(), r.mean_radius.begin() + nh);
  }
  summaries.push_back(std::move(s));
  if (keep_states_) {
    Trajectory t;
    t.num_agents = r.num_agents;
    t.num_rows = r.num_rows;
    t.state.assign(r.state.begin(), r.state.begin() + static_cast<size_t>(r.num_rows) * n * 4);
    trajectories.push_back(std::move(t));
  }
}

}  // namespace endocp
