#include "engine/set_run.h"

#include <unistd.h>

#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include <fmt/format.h>

#include "common/stopwatch.h"
#include "engine/checkpoint_writer.h"
#include "engine/journal.h"
#include "engine/shard_merge.h"

namespace endocp {

void SetRunSpec::Validate() const {
  episode.Validate();
  solver.Validate();
  RequireField(begin >= 0 && end > begin, end, "SetRunSpec.end",
               fmt::format("expected a range 0 <= begin < end, got [{}, {})", begin, end));
  RequireField(info.first_episode_index == begin, info.first_episode_index,
               "SetRunSpec.info.first_episode_index",
               fmt::format("expected the range's begin {}, got {}", begin, info.first_episode_index));
  RequireIn(unit_episodes, kUnitEpisodesBounds, "SetRunSpec.unit_episodes");
  RequireThreadCount(threads, "SetRunSpec.threads");
  unit_storage.Validate();
}

namespace {

// An episode-set writer that keeps nothing: a process of a distributed run writes only the
// journal's units, and rank 0 joins the output from them.
class DiscardingSetWriter final : public EpisodeSetWriter {
 public:
  void Append(const EpisodeRecord&) override { ++count_; }
  void Finish() override {}
  int64_t num_episodes() const override { return count_; }

 private:
  int64_t count_ = 0;
};

// The units of a run with several processes: fixed-size ones, or one per process.
struct Unit {
  int64_t first = 0, last = 0;  // counted from the range's begin
  std::string name;
};

std::vector<Unit> UnitsOf(const SetRunSpec& s, int processes) {
  const int64_t episodes = s.end - s.begin;
  std::vector<Unit> units;
  if (s.unit_episodes > 0) {
    for (int64_t first = 0; first < episodes; first += s.unit_episodes)
      units.push_back({first, std::min(episodes, first + s.unit_episodes),
                       fmt::format("{}.{}", s.unit_prefix, first)});
    return units;
  }
  for (int r = 0; r < processes; ++r) {
    const Block b = BlockOf(episodes, r, processes);
    if (b.last > b.first)
      units.push_back({b.first, b.last, fmt::format("{}.{}-{}", s.unit_prefix, b.first, b.last)});
  }
  return units;
}

BatchSettings BatchOf(const SetRunSpec& s, int64_t first, int64_t last) {
  BatchSettings batch;
  batch.first_episode = s.begin + first;
  batch.end_episode = s.begin + last;
  batch.threads = s.threads;
  return batch;
}

// Episodes [first, end) of the range into `writer` in one batch, reporting progress over the
// whole range with `shown` (null: the batch's own metrics).
BatchResult RunRange(const SetRunSpec& s, int64_t first, EpisodeSetWriter& writer,
                     const AggregateMetrics* shown, const SetRunObserver& obs,
                     const std::atomic<bool>* cancel) {
  const int64_t episodes = s.end - s.begin;
  if (obs.begin) obs.begin(episodes);
  const BatchResult r = RunBatch(
      {s.episode, s.solver, s.predictor, BatchOf(s, first, episodes)}, &writer,
      [&](int64_t done, int64_t, const AggregateMetrics& m) {
        if (obs.progress) obs.progress(done - s.begin, episodes, shown != nullptr ? *shown : m);
      },
      cancel);
  if (obs.end) obs.end();
  return r;
}

// One process: the journal's units from the start of the range read back into `out`, the
// rest simulated into `out` and new units (or into `out` alone, without units).
SetRunResult RunInOneProcess(const SetRunSpec& s, RunJournal* journal, EpisodeSetWriter& out,
                             const SetRunObserver& obs, const std::atomic<bool>* cancel) {
  SetRunResult result;
  const int64_t episodes = s.end - s.begin;
  const Stopwatch clock;
  BatchResult r;
  if (s.unit_episodes == 0) {
    r = RunRange(s, 0, out, nullptr, obs, cancel);
    result.metrics = r.metrics;
  } else {
    const auto namer = [&](int64_t first) { return fmt::format("{}.{}", s.unit_prefix, first); };
    AggregateMetrics totals;
    result.replayed =
        ReplayCheckpoints(*journal, s.info, episodes, out, totals, &result.damaged, namer);
    if (obs.resumed && journal->resumed()) obs.resumed(result.replayed, episodes);
    CheckpointedSetWriter checkpointed(out, *journal, s.info, s.unit_episodes, result.replayed,
                                       &totals, namer, s.unit_storage);
    if (result.replayed < episodes) r = RunRange(s, result.replayed, checkpointed, &totals, obs, cancel);
    checkpointed.Close();  // a partly filled unit is dropped: the output has its episodes
    result.metrics = totals;
  }
  result.simulated = r.episodes_done;
  result.cancelled = r.cancelled;
  result.threads = BatchThreads(s.threads);
  result.simulate_s = clock.Seconds();
  return result;
}

// This process's missing units, simulated into the journal. Returns the batch's outcome;
// `totals` gets every record.
BatchResult SimulateUnits(const SetRunSpec& s, const RunJournal& journal,
                          const std::vector<Unit>& units, const std::vector<size_t>& mine,
                          AggregateMetrics& totals, const SetRunObserver& obs,
                          const std::atomic<bool>* cancel) {
  BatchResult all;
  int64_t total = 0;
  for (size_t i : mine) total += units[i].last - units[i].first;
  if (obs.begin) obs.begin(total);
  int64_t done_before = 0;
  for (size_t k = 0; k < mine.size() && !all.cancelled;) {
    // A run of consecutive fixed-size units is one batch; a process's unit is one alone.
    size_t j = k + 1;
    while (s.unit_episodes > 0 && j < mine.size() && mine[j] == mine[j - 1] + 1) ++j;
    const Unit& first = units[mine[k]];
    const Unit& last = units[mine[j - 1]];
    const int64_t chunk = s.unit_episodes > 0 ? s.unit_episodes : first.last - first.first;
    const std::string prefix = s.unit_prefix;
    const UnitNamer namer = s.unit_episodes > 0
                                ? UnitNamer([prefix](int64_t f) { return fmt::format("{}.{}", prefix, f); })
                                : UnitNamer([prefix, chunk](int64_t f) {
                                    return fmt::format("{}.{}-{}", prefix, f, f + chunk);
                                  });
    DiscardingSetWriter discard;
    CheckpointedSetWriter writer(discard, journal, s.info, chunk, first.first, &totals, namer,
                                 s.unit_storage);
    const BatchResult r = RunBatch(
        {s.episode, s.solver, s.predictor, BatchOf(s, first.first, last.last)}, &writer,
        [&](int64_t done, int64_t, const AggregateMetrics&) {
          if (obs.progress) obs.progress(done_before + done - s.begin - first.first, total, totals);
        },
        cancel);
    all.cancelled = r.cancelled;
    all.threads = r.threads;
    all.episodes_done += r.episodes_done;
    // The run's last unit is complete: full, or the range's shorter last one.
    if (!r.cancelled) writer.CommitUnit();
    writer.Close();
    done_before += r.episodes_done;
    k = j;
  }
  if (obs.end) obs.end();
  return all;
}

SetRunResult RunOverProcesses(const SetRunSpec& s, RunJournal& journal, EpisodeSetWriter* out,
                              Collective& ranks, const SetRunObserver& obs,
                              const std::atomic<bool>* cancel) {
  SetRunResult result;
  const Stopwatch clock;
  const std::vector<Unit> units = UnitsOf(s, ranks.size());
  // Rank 0 lists the units the journal holds, so every process acts on one listing.
  std::string held(units.size(), '0');
  if (ranks.rank() == 0) {
    int64_t held_episodes = 0;
    for (size_t u = 0; u < units.size(); ++u) {
      if (!journal.Has(units[u].name)) continue;
      held[u] = '1';
      held_episodes += units[u].last - units[u].first;
    }
    if (obs.resumed && journal.resumed()) obs.resumed(held_episodes, s.end - s.begin);
  }
  ranks.Broadcast(held, 0);
  std::vector<size_t> missing;
  for (size_t u = 0; u < units.size(); ++u)
    if (held[u] == '0') missing.push_back(u);
  const Block block = BlockOf(static_cast<int64_t>(missing.size()), ranks.rank(), ranks.size());
  const std::vector<size_t> mine(missing.begin() + block.first, missing.begin() + block.last);

  std::string failure;
  BatchResult mine_result;
  AggregateMetrics totals;
  try {
    mine_result = SimulateUnits(s, journal, units, mine, totals, obs, cancel);
  } catch (const std::exception& e) {
    failure = e.what();
  }
  result.cancelled = AgreeOnOutcome(ranks, failure, mine_result.cancelled);
  // What each rank runs on, also on a rank that had no unit left to simulate.
  result.threads = BatchThreads(s.threads);
  result.simulate_s = clock.Seconds();
  if (result.cancelled) return result;
  // The simulated counts and solve times, added in rank order (the units store no times).
  double solve_time = 0.0;
  for (const std::string& c : GatherStrings(ranks, fmt::format("{} {:a}", mine_result.episodes_done,
                                                               totals.solve_time_s))) {
    const size_t space = c.find(' ');
    result.simulated += std::stoll(c.substr(0, space));
    solve_time += std::strtod(c.c_str() + space + 1, nullptr);
  }

  // Rank 0 joins the units, in order, into the output; the others wait for its outcome.
  const Stopwatch join;
  RunOnRoot(ranks, [&] {
    ShardMergePlan plan;
    plan.info = s.info;
    plan.storage = s.unit_storage;
    plan.episodes = s.end - s.begin;
    for (const Unit& u : units)
      plan.shards.push_back({journal.UnitPath(u.name), u.first, u.last, 0});  // indices from 0
    if (obs.join_begin) obs.join_begin(plan.episodes);
    const ShardMergeResult merged =
        StreamEpisodes(plan, *out, [&](int64_t done, int64_t total) {
          if (obs.join_progress) obs.join_progress(done, total);
        }, cancel, s.threads);
    if (obs.join_end) obs.join_end();
    if (merged.cancelled)
      throw std::runtime_error("interrupted while joining the units into the output; --resume "
                               "joins them again");
    result.metrics = merged.metrics;
    result.replayed = plan.episodes - result.simulated;
    if (s.remove_units) {
      for (const ShardInput& u : plan.shards) {
        if (unlink(u.path.c_str()) != 0 && errno != ENOENT)
          throw std::runtime_error(fmt::format("{}: cannot remove: {}", u.path, std::strerror(errno)));
      }
    }
  });
  result.metrics.solve_time_s = solve_time;
  result.join_s = join.Seconds();
  return result;
}

}  // namespace

SetRunResult RunEpisodeSet(const SetRunSpec& spec, RunJournal* journal, EpisodeSetWriter* out,
                           Collective& processes, const SetRunObserver& observer,
                           const std::atomic<bool>* cancel) {
  spec.Validate();
  if (processes.rank() == 0 && out == nullptr)
    throw std::invalid_argument("RunEpisodeSet: rank 0 needs the output's writer");
  if (journal == nullptr && (processes.distributed() || spec.unit_episodes > 0))
    throw std::invalid_argument("RunEpisodeSet: units need a journal");
  if (!processes.distributed()) return RunInOneProcess(spec, journal, *out, observer, cancel);
  return RunOverProcesses(spec, *journal, out, processes, observer, cancel);
}

}  // namespace endocp
