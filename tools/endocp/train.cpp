// endocp train: fit the LSTM trajectory predictor to episodes written by `endocp simulate`
// and report its ADE/FDE against constant velocity (docs/predictor.md).
#include <cmath>
#include <cstdlib>
#include <memory>

#include <fmt/format.h>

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

}  // namespace

std::function<int()> RegisterTrain(CLI::App& app) {
  auto [opts, sub, reg] = AddSubcommand<TrainOptions>(
      app, "train",
      "Train the LSTM trajectory predictor on episodes written by 'endocp simulate' (BPTT\n"
      "through the recursive H-step roll-out, Adam, early stopping on a seeded validation\n"
      "split) and write the model to an HDF5 file for 'endocp simulate --predictor lstm'.\n"
      "Ends with an ADE/FDE table against constant velocity (docs/predictor.md).\n"
      "Example: endocp train --data run.h5 --episodes 0:1000 --test-episodes 1000: --out lstm.h5");
  TrainOptions& o = *opts;
  LstmTrainSettings& train = o.train;
  reg->Add("data", o.data.paths, "HDF5 file written by endocp simulate; repeat it (or give "
           "several files after one --data) to read several files as one, in order, e.g. the "
           "shards of a sharded run: the same model as from their merged file")
      ->required();
  reg->Add("group", o.data.groups, "Episode sets (groups) in --data to train on; repeatable");
  reg->Add("episodes", o.episodes, "Episode range A:B of every group for training and validation "
           "(empty = all)");
  reg->Add("test-episodes", o.test_episodes, "Held-out range A:B (or A:) of every group, only "
           "for the final ADE/FDE table; must not overlap --episodes");
  reg->Add("out", o.out, "Output model file (HDF5, written atomically)", false);
  RegisterLstmOptions(*reg, train, "");
  reg->Add("neighbours", o.neighbours, "Nearest other agents in the features; -1 = N-1 of the "
           "data")->check(Within(Bounds::Closed(-1, kLstmMaxNeighbours)));
  reg->Add("horizon", train.horizon, LstmTrainSettings::kHorizonBounds,
           "Prediction horizon H of the roll-out loss and the table [steps]");
  reg->Add("threads", train.threads, LstmTrainSettings::kThreadsBounds,
           "Threads; 0 = all cores, at most 4 x the usable cores (the weights do not depend on it)", false);
  reg->Add("cache-mb", o.cache_mb, "Memory for episodes kept after their first read [MiB]", false)
      ->check(Within(Bounds::AtLeast(0)));
  RegisterChecksumOption(*reg, o.no_checksum);
  reg->AddFlag("no-progress", o.no_progress, "Do not print the progress line", false);
  RegisterOutputOptions(*reg, o.output, "Print every epoch, the outcome and the ADE/FDE tables "
                        "as JSON");
  reg->AddFlag("resume", o.resume, "Continue an interrupted training with this --out from its "
               "last completed epoch (same options and data required); the model file is "
               "identical to an uninterrupted run's", false);
  AddPrintConfigFlag(sub, o.print_config);

  return [opts = opts, reg = reg]() -> int {
    TrainOptions& o = *opts;
    LstmTrainSettings& s = o.train;
    reg->Validate(s);
    if (o.print_config) {
      fmt::print("{}", reg->ToToml("train", false));
      return 0;
    }
    CheckOutputPath("--out", o.out, o.data.paths);
    const CommandOutput console(o.output);
    TrainingDataSettings& data = o.data;
    data.cache_bytes = o.cache_mb << 20;
    ParseEpisodeRange(o.episodes, "--episodes", data.episode_begin, data.episode_end);
    TrainingDataSettings test = data;
    const bool has_test = !o.test_episodes.empty();
    if (has_test) {
      ParseEpisodeRange(o.test_episodes, "--test-episodes", test.episode_begin, test.episode_end);
      const bool disjoint = (data.episode_end >= 0 && test.episode_begin >= data.episode_end) ||
                            (test.episode_end >= 0 && data.episode_begin >= test.episode_end);
      if (!disjoint)
        throw UsageError(fmt::format("--test-episodes '{}' overlaps --episodes '{}'",
                                     o.test_episodes, o.episodes.empty() ? "(all)" : o.episodes));
    }
    H5TrajectorySource source(data);

    int max_others = 0;
    for (int64_t i = 0; i < source.size(); ++i) max_others = std::max(max_others, source.num_agents(i) - 1);
    s.model.neighbours = o.neighbours >= 0 ? o.neighbours : std::min(max_others, kLstmMaxNeighbours);
    s.Validate();

    fmt::print("endocp train: {} episodes from {} ({} group{}), dt {} s, {} layer(s) x {} hidden, "
               "{} neighbour(s), H = {}\n",
               source.size(),
               data.paths.size() == 1 ? data.paths[0]
                                      : fmt::format("{} files", data.paths.size()),
               data.groups.size(), data.groups.size() == 1 ? "" : "s",
               source.dt(), s.model.num_layers, s.model.hidden, s.model.neighbours, s.horizon);
    std::unique_ptr<Progress> progress;
    int epoch_now = 1;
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
      fmt::print("epoch {:>3}/{}  train {:.6f} m^2  val {:.6f} m^2  {:>6.1f} s  {:>8.0f} windows/s{}\n",
                 r.epoch, s.epochs, r.train_loss, r.validation_loss, r.seconds,
                 r.windows_per_second, r.improved ? "  *best" : "");
      std::fflush(stdout);
    };
    // Every completed epoch is checkpointed in <out>.parts/ (atomically), so a killed run
    // loses at most the epoch in flight and --resume continues it.
    const std::string config = reg->ToToml("train", true);
    // Under mpirun every rank trains on the same data, each its block of every batch's
    // gradient chunks; rank 0 holds the journal, saves the checkpoints and writes the model.
    Collective& ranks = Processes();
    std::unique_ptr<RunJournal> journal =
        OpenRunJournal(o.out, config, o.resume, DataInputs(data.paths));
    const std::string checkpoint_path = journal->UnitPath("checkpoint");
    std::string has_checkpoint = journal->Has("checkpoint") ? "1" : "0";
    ranks.Broadcast(has_checkpoint, 0);  // one decision for every rank
    std::unique_ptr<LstmTrainCheckpoint> resume_from;
    if (has_checkpoint == "1") {
      std::string failure;
      try {
        resume_from = std::make_unique<LstmTrainCheckpoint>(LoadTrainCheckpoint(checkpoint_path));
      } catch (const std::exception& e) {
        if (!ranks.distributed()) throw;
        failure = e.what();
      }
      AgreeOnOutcome(failure, false);
      epoch_now = resume_from->optimizer.epoch + 1;
      fmt::print("resuming after epoch {} (best so far: epoch {}, val {:.6f} m^2)\n",
                 resume_from->optimizer.epoch, resume_from->best_epoch, resume_from->best_loss);
    }
    LstmTrainResult result = TrainLstm(
        source, s, on_epoch, on_batch, &g_cancel, resume_from.get(),
        [&](const LstmTrainCheckpoint& c) {
          if (ranks.rank() == 0) SaveTrainCheckpoint(c, checkpoint_path);
        },
        &ranks);
    if (progress) progress->Finish();
    if (result.cancelled) {
      if (ranks.rank() != 0) return 130;
      PrintErr(
                 "endocp train: interrupted after {} epochs; no model written to {}; add "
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
    OnRoot([&] {  // the other ranks wait for rank 0's write, so that every rank ends alike
      SaveLstmModel(*result.model, o.out, !o.no_checksum);
      RemoveJournal(*journal);
    });
    if (ranks.rank() != 0) return 0;  // the tables are rank 0's
    fmt::print("model written to {}\n", o.out);

    const std::shared_ptr<const LstmModel> model = result.model;
    nlohmann::ordered_json tables = {{"validation", nullptr}, {"test", nullptr}};
    if (!result.validation_episodes.empty()) {
      const std::vector<Row> rows =
          Compare(model, source, result.validation_episodes, s.horizon, s.threads);
      if (console.tables())
        PrintTable(fmt::format("Validation split: {} episodes", result.validation_episodes.size()),
                   rows, s.horizon);
      tables["validation"] = DisplacementTableJson("validation split",
                                                   result.validation_episodes.size(), rows);
    }
    if (has_test) {
      H5TrajectorySource held_out(test);
      std::vector<int64_t> all(held_out.size());
      for (int64_t i = 0; i < held_out.size(); ++i) all[i] = i;
      const std::vector<Row> rows = Compare(model, held_out, all, s.horizon, s.threads);
      if (console.tables())
        PrintTable(fmt::format("Held-out episodes {}: {} episodes", o.test_episodes, all.size()),
                   rows, s.horizon);
      tables["test"] = DisplacementTableJson(o.test_episodes, held_out.size(), rows);
    }
    nlohmann::ordered_json doc = {{"data", data.paths},
                                  {"groups", data.groups},
                                  {"episodes", source.size()},
                                  {"dt_s", source.dt()},
                                  {"layers", s.model.num_layers},
                                  {"hidden", s.model.hidden},
                                  {"neighbours", s.model.neighbours},
                                  {"horizon", s.horizon}};
    doc.update(TrainJson(result, o.out, std::move(tables)));
    console.Emit(doc);
    return 0;
  };
}

}  // namespace endocp::cli
