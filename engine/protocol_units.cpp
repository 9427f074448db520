#include "engine/protocol_units.h"

#include <algorithm>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include <fmt/format.h>

#include "common/stopwatch.h"
#include "engine/episode_set_reader.h"
#include "engine/h5_output.h"
#include "engine/journal.h"
#include "engine/set_run.h"
#include "predictors/lstm_model.h"

namespace endocp::protocol {
namespace {

// The SetId name of every test set: every method and iteration is tested on the same
// scenarios.
constexpr char kTestScenarios[] = "test";

// A journal unit name: the set's path with '.' for '/'.
std::string UnitName(std::string name) {
  for (char& c : name)
    if (c == '/') c = '.';
  return name;
}

// `data` with what `tee` collected moved into it.
SetData Collected(SetData data, CollectingWriter& tee) {
  data.episodes = std::move(tee.summaries);
  data.trajectories = std::move(tee.trajectories);
  return data;
}

}  // namespace

ProtocolUnits::ProtocolUnits(const ProtocolSettings& settings, RunJournal& journal,
                             const ProtocolObserver& observer, const std::atomic<bool>* cancel,
                             Collective& processes)
    : s_(settings), journal_(journal), obs_(observer), cancel_(cancel), ranks_(processes),
      n_(settings.episode.num_agents()) {}

// The set from the journal if it holds it, else simulated and committed to the journal.
SetData ProtocolUnits::RunSet(const SetSpec& spec) {
  SetData data;
  data.path = "/sets/" + spec.name;
  const std::string unit = "set." + UnitName(spec.name);
  const std::string file = journal_.UnitPath(unit);
  copies_.push_back({file, "/set", data.path});
  const bool keep_states = spec.role == SetRole::kTraining;
  if (Held(unit)) return ReadSet(file, std::move(data), keep_states);
  return SimulateSet(spec, unit, file, std::move(data), keep_states);
}

// Whether the journal holds `unit`, as rank 0 sees it (one answer for every rank).
bool ProtocolUnits::Held(const std::string& unit) {
  std::string held = journal_.Has(unit) ? "1" : "0";
  ranks_.Broadcast(held, 0);
  return held == "1";
}

// The episodes of set `spec` (its q, predictor mode and scenarios).
EpisodeSettings ProtocolUnits::SetEpisodes(const SetSpec& spec) const {
  EpisodeSettings es = s_.episode;
  es.q = spec.q;
  es.ignore_others = spec.ignore_others;
  es.set_id = SetId(spec.role == SetRole::kTest ? kTestScenarios : spec.name);
  es.aci = s_.aci;
  es.aci.enabled = spec.aci;
  es.aci.epsilon = s_.conformal.epsilon;
  return es;
}

// Set `spec` simulated (engine/set_run.h) into its unit `file`, which rank 0 commits to the
// journal: one process writes it directly and keeps what the protocol needs of it as it
// goes; several each simulate a block of it into a unit of their own
// ("<unit>.part.<first>-<last>"), which rank 0 joins into the set's unit, and every rank
// reads the set back.
SetData ProtocolUnits::SimulateSet(const SetSpec& spec, const std::string& unit,
                                   const std::string& file, SetData data, bool keep_states) {
  SetRunSpec run;
  run.episode = SetEpisodes(spec);
  run.solver = s_.solver;
  run.predictor = spec.predictor;
  run.info = MakeSetInfo(run.episode, spec.description);
  run.end = spec.episodes;
  run.threads = s_.threads;
  run.unit_prefix = unit + ".part";
  run.unit_storage = s_.storage;
  run.unit_storage.deflate_level = 0;  // temporary, like every checkpoint unit
  run.remove_units = true;             // the set's unit holds them once joined
  std::unique_ptr<H5Output> part;
  std::unique_ptr<EpisodeSetWriter> writer;
  RunOnRoot(ranks_, [&] {
    part = H5Output::Create(file, s_.storage);
    writer = part->BeginSet("/set", run.info);
  });
  std::unique_ptr<CollectingWriter> tee;
  if (!ranks_.distributed())
    tee = std::make_unique<CollectingWriter>(*writer, keep_states, run.episode.aci.enabled);
  SetRunObserver observer;
  observer.begin = [&](int64_t total) {
    if (obs_.begin) obs_.begin(spec.name, total);
  };
  observer.progress = [&](int64_t done, int64_t total, const AggregateMetrics& m) {
    if (obs_.progress) obs_.progress(done, total, ProgressDetail(m));
  };
  observer.end = [&] {
    if (obs_.end) obs_.end();
  };
  const SetRunResult r = RunEpisodeSet(run, &journal_, tee ? tee.get() : writer.get(), ranks_,
                                       observer, cancel_);
  if (r.cancelled) throw Cancelled{};  // `part` is destroyed uncommitted: nothing is left
  counts_.episodes_simulated += r.simulated;
  RunOnRoot(ranks_, [&] {
    writer->Finish();
    part->Commit();
  });
  if (tee) return Collected(std::move(data), *tee);
  return ReadSet(file, std::move(data), keep_states, false);
}

// A set the journal holds, read back episode by episode (`resumed`: it was there before
// this run, so it counts and is logged as resumed).
SetData ProtocolUnits::ReadSet(const std::string& file, SetData data, bool keep_states,
                               bool resumed) {
  std::unique_ptr<EpisodeSetReader> reader = EpisodeSetReader::Open(file, "/set");
  EpisodeRecord rec;
  NullSetWriter null;
  CollectingWriter tee(null, keep_states, reader->info().aci);
  for (int64_t e = 0; e < reader->summary().num_episodes; ++e) {
    reader->ReadEpisode(e, rec);
    tee.Append(rec);
  }
  data = Collected(std::move(data), tee);
  if (!resumed) return data;
  ++counts_.units_resumed;
  Log(fmt::format("  {}: {} episodes read back from the journal", data.path, data.episodes.size()));
  return data;
}

// Predictor `name` from the journal if it holds it, else trained on the states of `sets`
// and committed to the journal.
PredictorSettings ProtocolUnits::Train(const std::string& name,
                                        const std::vector<const SetData*>& sets) {
  const std::string unit = "predictor." + name;
  const std::string file = journal_.UnitPath(unit);
  const std::string group = "/predictors/" + name;
  copies_.push_back({file, "/model", group});
  PredictorSettings p;
  p.kind = PredictorKind::kLstm;
  if (Held(unit)) {
    p.lstm_model = LoadLstmModel(file, "/model");
    ++counts_.units_resumed;
    Log(fmt::format("  predictor {}: read back from the journal", name));
    return p;
  }
  p.lstm_model = TrainPredictor(name, file, sets);
  return p;
}

std::shared_ptr<LstmModel> ProtocolUnits::TrainPredictor(const std::string& name,
                                                          const std::string& file,
                                                          const std::vector<const SetData*>& sets) {
  std::vector<Trajectory> episodes;
  for (const SetData* s : sets)
    episodes.insert(episodes.end(), s->trajectories.begin(), s->trajectories.end());
  const int64_t count = static_cast<int64_t>(episodes.size());
  InMemoryTrajectorySource source(std::move(episodes), s_.episode.mpc.model.dt);
  LstmTrainSettings ts = s_.train;
  ts.model.neighbours = std::min(n_ - 1, kLstmMaxNeighbours);
  ts.seed = s_.train.seed ^ SetId("predictor/" + name);
  ts.threads = s_.threads;
  const std::string stage = fmt::format("train predictor {} ({} episodes)", name, count);
  if (obs_.begin) obs_.begin(stage, ts.epochs);
  const Stopwatch clock;
  LstmTrainHooks hooks;
  hooks.on_epoch = [&](const LstmEpochReport& e) {
    if (obs_.progress)
      obs_.progress(e.epoch, ts.epochs,
                    fmt::format("val {:.5f} m^2{}", e.validation_loss, e.improved ? " *" : ""));
  };
  hooks.cancel = cancel_;
  hooks.processes = &ranks_;
  LstmTrainResult r = TrainLstm(source, ts, hooks);
  if (obs_.end) obs_.end();
  if (r.cancelled) throw Cancelled{};
  const double secs = clock.Seconds();
  counts_.training_time_s += secs;
  r.model->training_info = fmt::format(
      "endocp reproduce: predictor {} trained on {} episodes; seed {}; best epoch {} of {}, "
      "validation loss {} m^2",
      name, count, ts.seed, r.best_epoch, r.epochs.size(), r.best_validation_loss);
  // Every rank has the same model; rank 0 commits it.
  RunOnRoot(ranks_, [&] {
    std::unique_ptr<H5Output> part = H5Output::Create(file, s_.storage);
    part->WithGroup("/model", [&](int64_t id) {
      WriteLstmModel(*r.model, id, file + ":/model", s_.storage.checksum);
    });
    part->Commit();
  });
  Log(fmt::format("  predictor {}: {} episodes, {} epochs (best {}), validation loss {:.5f} m^2, "
                  "{:.1f} s",
                  name, count, r.epochs.size(), r.best_epoch, r.best_validation_loss, secs));
  return r.model;
}

}  // namespace endocp::protocol
