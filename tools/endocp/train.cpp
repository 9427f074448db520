// endocp train: fit the LSTM trajectory predictor to episodes written by `endocp simulate`
// and report its ADE/FDE against constant velocity (docs/predictor.md).
#include <cmath>
#include <cstdlib>
#include <memory>

#include <fmt/format.h>

#include "common/atomic_file.h"
#include "engine/episode_set_reader.h"
#include "engine/journal.h"
#include "engine/training_data.h"
#include "predictors/evaluate.h"
#include "predictors/lstm_model.h"
#include "predictors/lstm_trainer.h"
#include "predictors/predictor.h"
#include "tools/endocp/console.h"
#include "tools/endocp/commands.h"
#include "tools/endocp/config_registry.h"
#include "tools/endocp/output_mode.h"
#include "tools/endocp/processes.h"
#include "tools/endocp/progress.h"
#include "tools/endocp/shared_options.h"
#include "tools/endocp/summary_json.h"
#include "tools/endocp/validators.h"

namespace endocp::cli {
namespace {

// What `train` runs: the library's settings, which most options bind to, and the inputs
// that only the command line has.
struct TrainOptions {
  TrainingDataSettings data;   // all but the episode range and cache_bytes (from below)
  LstmTrainSettings train;     // all but model.neighbours (from --neighbours and the data)
  std::string episodes;        // "A:B", empty = all
  std::string test_episodes;   // "A:B", empty = none
  std::string out = "lstm_model.h5";
  int neighbours = -1;         // -1 = N − 1 of the data
  int64_t cache_mb = TrainingDataSettings{}.cache_bytes >> 20;  // data.cache_bytes [MiB]
  bool no_progress = false;
  OutputSettings output;
  bool no_checksum = false;    // the model file's weights carry no Fletcher-32 checksums
  bool resume = false;
  bool print_config = false;
};

// Each --data file, which a resume must find unchanged.
std::vector<RunJournal::InputFile> DataInputs(const std::vector<std::string>& paths) {
  std::vector<RunJournal::InputFile> inputs;
  for (const std::string& p : paths) inputs.push_back({"--data", p});
  return inputs;
}

using Row = PredictorRow;

void PrintTable(const std::string& title, const std::vector<Row>& rows, int horizon) {
  fmt::print("\n{} (H = {}, {} windows = episode x agent x t)\n", title, horizon,
             rows.empty() ? 0 : rows[0].e.windows);
  fmt::print("  {:<14}{:>10}{:>10}{:>14}{:>14}\n", "predictor", "ADE [m]", "FDE [m]",
             "ADE vs cv", "FDE vs cv");
  const DisplacementErrors& cv = rows[0].e;
  for (const Row& r : rows) {
    const double da = cv.ade > 0 ? 100.0 * (r.e.ade - cv.ade) / cv.ade : 0.0;
    const double df = cv.fde > 0 ? 100.0 * (r.e.fde - cv.fde) / cv.fde : 0.0;
    fmt::print("  {:<14}{:>10.4f}{:>10.4f}{:>13.1f}%{:>13.1f}%{}\n", r.name, r.e.ade, r.e.fde, da,
               df, r.e.failed ? fmt::format("  ({} failed predictions)", r.e.failed) : "");
  }
}

std::vector<Row> Compare(const std::shared_ptr<const LstmModel>& model, TrajectorySource& source,
                         const std::vector<int64_t>& episodes, int horizon, int threads) {
  PredictorSettings cv;
  PredictorSettings lstm;
  lstm.kind = PredictorKind::kLstm;
  lstm.lstm_model = model;
  const double dt = source.dt();
  std::vector<Row> rows;
  rows.push_back({"cv", EvaluatePredictor([&] { return MakePredictor(cv); }, source, episodes,
                                          horizon, threads)});
  rows.push_back({"cv-kinematic",
                  EvaluatePredictor([&] { return std::make_unique<KinematicVelocityPredictor>(dt); },
                                    source, episodes, horizon, threads)});
  rows.push_back({"lstm", EvaluatePredictor([&] { return MakePredictor(lstm); }, source, episodes,
                                            horizon, threads)});
  return rows;
}

// --data, --group and the two ranges.
void BindData(ConfigRegistry& reg, TrainOptions& o) {
  reg.Add("data", o.data.paths, "HDF5 file written by endocp simulate; repeat it (or give "
          "several files after one --data) to read several files as one, in order, e.g. the "
          "shards of a sharded run: the same model as from their merged file")
      ->required();
  reg.Add("group", o.data.groups, "Episode sets (groups) in --data to train on; repeatable");
  reg.Add("episodes", o.episodes, "Episode range A:B of every group for training and validation "
          "(empty = all; a range past the data is refused)");
  reg.Add("test-episodes", o.test_episodes, "Held-out range A:B (or A:) of every group, only "
          "for the final ADE/FDE table; must not overlap --episodes");
}

// The model, its training and the run's files.
void BindTraining(ConfigRegistry& reg, TrainOptions& o) {
  LstmTrainSettings& train = o.train;
  reg.Add("out", o.out, "Output model file (HDF5, written atomically)", false);
  RegisterLstmOptions(reg, train, "");
  reg.Add("neighbours", o.neighbours, "Nearest other agents in the features; -1 = N-1 of the "
          "data")->check(Within(Bounds::Closed(-1, kLstmMaxNeighbours)));
  reg.Add("horizon", train.horizon, LstmTrainSettings::kHorizonBounds,
          "Prediction horizon H of the roll-out loss and the table [steps]");
  reg.Add("threads", train.threads, LstmTrainSettings::kThreadsBounds,
          "Threads; 0 = all cores, at most 4 x the usable cores (the weights do not depend on "
          "it)", false);
  reg.Add("cache-mb", o.cache_mb, "Memory for episodes kept after their first read [MiB]", false)
      ->check(Within(Bounds::AtLeast(0)));
  RegisterChecksumOption(reg, o.no_checksum);
  reg.AddFlag("no-progress", o.no_progress, "Do not print the progress line", false);
  RegisterOutputOptions(reg, o.output, "Print every epoch, the outcome and the ADE/FDE tables "
                        "as JSON");
  reg.AddFlag("resume", o.resume, "Continue an interrupted training with this --out from its "
              "last completed epoch (same options and data required); the model file is "
              "identical to an uninterrupted run's", false);
}

// The training and held-out data, both opened and their ranges checked before any work.
struct TrainData {
  std::unique_ptr<H5TrajectorySource> train;
  std::unique_ptr<H5TrajectorySource> test;  // null without --test-episodes
};

// One of them, its errors named for the option at fault: --data for a file that is missing,
// of the wrong kind or repeated, `range_option` for a range the data does not hold.
std::unique_ptr<H5TrajectorySource> OpenSource(const TrainingDataSettings& settings,
                                               const char* range_option) {
  try {
    return std::make_unique<H5TrajectorySource>(settings);
  } catch (const std::invalid_argument& e) {
    const bool file = dynamic_cast<const SetInputError*>(&e) != nullptr ||
                      dynamic_cast<const InputFileError*>(&e) != nullptr;
    throw UsageError(std::string(file ? "--data" : range_option) + ": " + e.what());
  }
}

TrainData OpenData(TrainOptions& o) {
  TrainingDataSettings& data = o.data;
  data.cache_bytes = o.cache_mb << 20;
  ParseEpisodeRange(o.episodes, "--episodes", data.episode_begin, data.episode_end);
  TrainData d;
  if (!o.test_episodes.empty()) {
    TrainingDataSettings test = data;
    ParseEpisodeRange(o.test_episodes, "--test-episodes", test.episode_begin, test.episode_end);
    const bool disjoint = (data.episode_end >= 0 && test.episode_begin >= data.episode_end) ||
                          (test.episode_end >= 0 && data.episode_begin >= test.episode_end);
    if (!disjoint)
      throw UsageError(fmt::format("--test-episodes '{}' overlaps --episodes '{}'",
                                   o.test_episodes, o.episodes.empty() ? "(all)" : o.episodes));
    d.test = OpenSource(test, "--test-episodes");
  }
  d.train = OpenSource(data, "--episodes");
  int max_others = 0;
  for (int64_t i = 0; i < d.train->size(); ++i)
    max_others = std::max(max_others, d.train->num_agents(i) - 1);
  o.train.model.neighbours =
      o.neighbours >= 0 ? o.neighbours : std::min(max_others, kLstmMaxNeighbours);
  o.train.Validate();
  return d;
}

// The interrupted run's last checkpoint, if the journal holds one (every rank reads it).
std::unique_ptr<LstmTrainCheckpoint> ResumeFrom(RunJournal& journal) {
  Collective& ranks = Processes();
  std::string has_checkpoint = journal.Has("checkpoint") ? "1" : "0";
  ranks.Broadcast(has_checkpoint, 0);  // one decision for every rank
  if (has_checkpoint != "1") return nullptr;
  std::unique_ptr<LstmTrainCheckpoint> from;
  std::string failure;
  try {
    from = std::make_unique<LstmTrainCheckpoint>(LoadTrainCheckpoint(journal.UnitPath("checkpoint")));
  } catch (const std::exception& e) {
    if (!ranks.distributed()) throw;
    failure = e.what();
  }
  AgreeOnOutcome(failure, false);
  fmt::print("resuming after epoch {} (best so far: epoch {}, val {:.6f} m^2)\n",
             from->optimizer.epoch, from->best_epoch, from->best_loss);
  return from;
}

// TrainLstm with the progress line and one line per epoch.
LstmTrainResult Train(const TrainOptions& o, TrajectorySource& source, RunJournal& journal,
                      const CommandOutput& console) {
  const LstmTrainSettings& s = o.train;
  std::unique_ptr<LstmTrainCheckpoint> resume_from = ResumeFrom(journal);
  std::unique_ptr<Progress> progress;
  int epoch_now = resume_from ? resume_from->optimizer.epoch + 1 : 1;
  auto on_batch = [&](int64_t done, int64_t total) {
    if (!progress)
      progress = std::make_unique<Progress>(fmt::format("epoch {}", epoch_now), total,
                                            !o.no_progress && console.progress());
    progress->Update(done, "agent-episodes");
  };
  auto on_epoch = [&](const LstmEpochReport& r) {
    if (progress) progress->Finish();
    progress.reset();
    epoch_now = r.epoch + 1;
    fmt::print("epoch {:>3}/{}  train {:.6f} m^2  val {:.6f} m^2  {:>6.1f} s  {:>8.0f} "
               "windows/s{}\n",
               r.epoch, s.epochs, r.train_loss, r.validation_loss, r.seconds,
               r.windows_per_second, r.improved ? "  *best" : "");
    std::fflush(stdout);
  };
  const std::string checkpoint_path = journal.UnitPath("checkpoint");
  Collective& ranks = Processes();
  LstmTrainHooks hooks;
  hooks.on_epoch = on_epoch;
  hooks.on_batch = on_batch;
  hooks.cancel = &g_cancel;
  hooks.resume_from = resume_from.get();
  hooks.on_checkpoint = [&](const LstmTrainCheckpoint& c) {
    if (ranks.rank() == 0) SaveTrainCheckpoint(c, checkpoint_path);
  };
  hooks.processes = &ranks;
  LstmTrainResult result = TrainLstm(source, s, hooks);
  if (progress) progress->Finish();
  return result;
}

// The ADE/FDE tables of the validation split and the held-out range (empty when absent).
struct Tables {
  std::vector<Row> validation, test;
};

Tables Evaluate(const TrainOptions& o, const LstmTrainResult& result, TrainData& data) {
  const LstmTrainSettings& s = o.train;
  Tables t;
  if (!result.validation_episodes.empty())
    t.validation = Compare(result.model, *data.train, result.validation_episodes, s.horizon, s.threads);
  if (data.test) {
    std::vector<int64_t> all(data.test->size());
    for (int64_t i = 0; i < data.test->size(); ++i) all[i] = i;
    t.test = Compare(result.model, *data.test, all, s.horizon, s.threads);
  }
  return t;
}

// The tables printed (unless --json or --quiet), and as the document's "validation" and
// "test" (null when absent).
nlohmann::ordered_json Show(const TrainOptions& o, const LstmTrainResult& result, const Tables& t,
                            const TrainData& data, const CommandOutput& console) {
  const int h = o.train.horizon;
  nlohmann::ordered_json tables = {{"validation", nullptr}, {"test", nullptr}};
  if (!t.validation.empty()) {
    const size_t n = result.validation_episodes.size();
    if (console.tables()) PrintTable(fmt::format("Validation split: {} episodes", n), t.validation, h);
    tables["validation"] = DisplacementTableJson("validation split", n, t.validation);
  }
  if (!t.test.empty()) {
    const int64_t n = data.test->size();
    if (console.tables())
      PrintTable(fmt::format("Held-out episodes {}: {} episodes", o.test_episodes, n), t.test, h);
    tables["test"] = DisplacementTableJson(o.test_episodes, n, t.test);
  }
  return tables;
}

int Run(TrainOptions& o, const ConfigRegistry& reg) {
  const LstmTrainSettings& s = o.train;
  reg.Validate(s);
  if (o.print_config) {
    fmt::print("{}", reg.ToToml("train", false));
    return 0;
  }
  CheckOutputPath("--out", o.out, o.data.paths);
  const CommandOutput console(o.output);
  TrainData data = OpenData(o);
  const TrainingDataSettings& d = o.data;
  fmt::print("endocp train: {} episodes from {} ({} group{}), dt {} s, {} layer(s) x {} hidden, "
             "{} neighbour(s), H = {}\n",
             data.train->size(), d.paths.size() == 1 ? d.paths[0] : fmt::format("{} files", d.paths.size()),
             d.groups.size(), d.groups.size() == 1 ? "" : "s", data.train->dt(),
             s.model.num_layers, s.model.hidden, s.model.neighbours, s.horizon);
  // Every completed epoch is checkpointed in <out>.parts/ (atomically), so a killed run
  // loses at most the epoch in flight and --resume continues it. Under mpirun every rank
  // trains on the same data, each its block of every batch's gradient chunks; rank 0 holds
  // the journal, saves the checkpoints and writes the model.
  const std::string config = reg.ToToml("train", true);
  std::unique_ptr<RunJournal> journal = OpenRunJournal(o.out, config, o.resume, DataInputs(d.paths));
  LstmTrainResult result = Train(o, *data.train, *journal, console);
  if (result.cancelled) {
    if (Processes().rank() == 0)
      PrintErr("endocp train: interrupted after {} epochs; no model written to {}; add "
               "--resume to the same command to continue from the last completed epoch\n",
               result.epochs.size(), o.out);
    return 130;
  }
  fmt::print("{} after {} epochs in {:.1f} s; best epoch {} (val {:.6f} m^2)\n",
             result.stopped_early ? "stopped early" : "finished", result.epochs.size(),
             result.seconds, result.best_epoch, result.best_validation_loss);
  result.model->training_info =
      config +
      fmt::format("# result: best_epoch = {}, best_validation_loss = {}, epochs = {}\n",
                  result.best_epoch, result.best_validation_loss, result.epochs.size()) +
      "# build: " + BuildSummary() + "\n";
  // The tables before the model file: a failure in them leaves nothing at --out.
  Tables tables;
  if (Processes().rank() == 0) tables = Evaluate(o, result, data);
  OnRoot([&] {  // the other ranks wait for rank 0's write, so that every rank ends alike
    SaveLstmModel(*result.model, o.out, !o.no_checksum);
    RemoveJournal(*journal);
  });
  if (Processes().rank() != 0) return 0;  // the tables are rank 0's
  fmt::print("model written to {}\n", o.out);
  nlohmann::ordered_json doc = {{"data", d.paths},           {"groups", d.groups},
                                {"episodes", data.train->size()}, {"dt_s", data.train->dt()},
                                {"layers", s.model.num_layers}, {"hidden", s.model.hidden},
                                {"neighbours", s.model.neighbours}, {"horizon", s.horizon}};
  doc.update(TrainJson(result, o.out, Show(o, result, tables, data, console)));
  console.Emit(doc);
  return 0;
}

}  // namespace

std::function<int()> RegisterTrain(CLI::App& app) {
  auto [opts, sub, reg] = AddSubcommand<TrainOptions>(
      app, "train",
      "Train the LSTM trajectory predictor on episodes written by 'endocp simulate' (BPTT\n"
      "through the recursive H-step roll-out, Adam, early stopping on a seeded validation\n"
      "split) and write the model to an HDF5 file for 'endocp simulate --predictor lstm'.\n"
      "Ends with an ADE/FDE table against constant velocity (docs/predictor.md). Every range\n"
      "and input is checked before any training.\n"
      "Example: endocp train --data run.h5 --episodes 0:800 --test-episodes 800:1000 --out lstm.h5");
  BindData(*reg, *opts);
  BindTraining(*reg, *opts);
  AddPrintConfigFlag(sub, opts->print_config);
  return [opts = opts, reg = reg]() -> int { return Run(*opts, *reg); };
}

}  // namespace endocp::cli
