// export_lstm_sequences: writes the agent-episodes `endocp train` trains on, in each agent's
// frame, with the trainer's own split, normalisation and initial weights, so that a peer
// implementation (bench/peers/torch_lstm.py) trains on exactly the same data from the same
// starting point. Layout: docs/file_format.md ("LSTM sequence exports").
//
// The split, the normalisation and the initial weights come from an LstmTrainer built with
// the same data and settings as `endocp train --data D --episodes A:B --seed S ...`, so
// they are the trainer's, not a copy of its arithmetic.
#include <hdf5.h>

#include <cstdint>
#include <cstdio>
#include <string>
#include <utility>
#include <vector>

#include <CLI/CLI.hpp>
#include <fmt/format.h>

#include "common/atomic_file.h"
#include "common/hdf5_handle.h"
#include "engine/training_data.h"
#include "predictors/lstm_model.h"
#include "predictors/lstm_sequence_graph.h"
#include "predictors/lstm_trainer.h"

namespace endocp {
namespace {

inline constexpr char kSequenceExportFormat[] = "endocp-lstm-sequences";
inline constexpr int kSequenceExportVersion = 1;

enum Split : int8_t { kTrain = 0, kValidation = 1, kTest = 2 };

// Every agent-episode, concatenated: frame rows (rows, N, 4) and per-sequence columns.
struct Export {
  int num_agents = -1;
  std::vector<double> frame;      // (R, N, 4): slot 0 the agent (P, d), then the others
  std::vector<int64_t> offset{0};  // (S + 1) rows of sequence s: [offset[s], offset[s + 1])
  std::vector<int8_t> split;      // (S)
  std::vector<int64_t> episode;   // (S) index in its source (the training or the test range)
  std::vector<int32_t> agent;     // (S)
};

void AddEpisodes(TrajectorySource& source, const std::vector<int64_t>& episodes, Split split,
                 const std::string& what, Export& out) {
  Trajectory tr;
  AgentSequence seq;
  for (int64_t e : episodes) {
    source.Load(e, tr);
    if (out.num_agents < 0) out.num_agents = tr.num_agents;
    if (tr.num_agents != out.num_agents)
      throw std::invalid_argument(fmt::format("{} episode {} has {} agents, earlier ones {}: "
                                              "an export holds one agent count",
                                              what, e, tr.num_agents, out.num_agents));
    for (int a = 0; a < tr.num_agents; ++a) {
      MakeAgentSequence(tr, a, source.dt(), seq);
      for (int r = 0; r < seq.rows; ++r) {
        const FramePoint& p = seq.self[r];
        out.frame.insert(out.frame.end(), {p.px, p.py, p.dx, p.dy});
        for (int j = 0; j < seq.num_others; ++j) {
          const FramePoint& o = seq.others[static_cast<size_t>(r) * seq.num_others + j];
          out.frame.insert(out.frame.end(), {o.px, o.py, o.dx, o.dy});
        }
      }
      out.offset.push_back(out.offset.back() + seq.rows);
      out.split.push_back(split);
      out.episode.push_back(e);
      out.agent.push_back(a);
    }
  }
}

// Writes one HDF5 file: checks every call and names the object in its error.
class Writer {
 public:
  Writer(std::string path, hid_t file) : path_(std::move(path)), file_(file) {}

  template <class T>
  void Dataset(const std::string& name, hid_t type, const std::vector<hsize_t>& dims,
               const T* data) {
    h5::Handle space(Check(H5Screate_simple(static_cast<int>(dims.size()), dims.data(), nullptr),
                           name, "H5Screate_simple"),
                     H5Sclose);
    h5::Handle lcpl(Check(H5Pcreate(H5P_LINK_CREATE), name, "H5Pcreate"), H5Pclose);
    Check(H5Pset_create_intermediate_group(lcpl.get(), 1), name, "H5Pset_create_intermediate_group");
    h5::Handle set(Check(H5Dcreate2(file_, name.c_str(), type, space.get(), lcpl.get(), H5P_DEFAULT,
                                    H5P_DEFAULT),
                         name, "H5Dcreate2"),
                   H5Dclose);
    Check(H5Dwrite(set.get(), type, H5S_ALL, H5S_ALL, H5P_DEFAULT, data), name, "H5Dwrite");
  }
  template <class T>
  void Attribute(const char* name, hid_t type, T value) {
    h5::Handle space(Check(H5Screate(H5S_SCALAR), name, "H5Screate"), H5Sclose);
    h5::Handle attr(Check(H5Acreate2(file_, name, type, space.get(), H5P_DEFAULT, H5P_DEFAULT), name,
                          "H5Acreate2"),
                    H5Aclose);
    Check(H5Awrite(attr.get(), type, &value), name, "H5Awrite");
  }
  void StringAttribute(const char* name, const std::string& value) {
    h5::Handle type(Check(H5Tcopy(H5T_C_S1), name, "H5Tcopy"), H5Tclose);
    Check(H5Tset_size(type.get(), value.size()), name, "H5Tset_size");
    h5::Handle space(Check(H5Screate(H5S_SCALAR), name, "H5Screate"), H5Sclose);
    h5::Handle attr(Check(H5Acreate2(file_, name, type.get(), space.get(), H5P_DEFAULT, H5P_DEFAULT),
                          name, "H5Acreate2"),
                    H5Aclose);
    Check(H5Awrite(attr.get(), type.get(), value.data()), name, "H5Awrite");
  }
  hid_t Check(hid_t id, const std::string& what, const char* op) const {
    if (id < 0) h5::ThrowHdf5(path_, what, op);
    return id;
  }

 private:
  std::string path_;
  hid_t file_;
};

void WriteExport(const std::string& path, const Export& ex, const LstmTrainSettings& s,
                 const LstmModel& initial) {
  h5::QuietHdf5();
  const std::string temp = TemporaryPathFor(path);
  {
    h5::Handle file(H5Fcreate(temp.c_str(), H5F_ACC_EXCL, H5P_DEFAULT, H5P_DEFAULT), H5Fclose);
    if (!file.valid())
      throw std::runtime_error(fmt::format("{}: cannot create '{}': {}", path, temp, h5::TakeHdf5Error()));
    Writer w(path, file.get());
    const hsize_t rows = static_cast<hsize_t>(ex.offset.back());
    const hsize_t count = ex.split.size();
    w.Dataset("/sequences/frame", H5T_NATIVE_DOUBLE,
              {rows, static_cast<hsize_t>(ex.num_agents), 4}, ex.frame.data());
    w.Dataset("/sequences/offset", H5T_NATIVE_INT64, {count + 1}, ex.offset.data());
    w.Dataset("/sequences/split", H5T_NATIVE_INT8, {count}, ex.split.data());
    w.Dataset("/sequences/episode", H5T_NATIVE_INT64, {count}, ex.episode.data());
    w.Dataset("/sequences/agent", H5T_NATIVE_INT32, {count}, ex.agent.data());
    w.StringAttribute("format", kSequenceExportFormat);
    w.Attribute("format_version", H5T_NATIVE_INT32, kSequenceExportVersion);
    w.Attribute("horizon", H5T_NATIVE_INT32, s.horizon);
    w.Attribute("window_stride", H5T_NATIVE_INT32, s.window_stride);
    w.Attribute("history", H5T_NATIVE_INT32, s.history);
    w.Attribute("epochs", H5T_NATIVE_INT32, s.epochs);
    w.Attribute("batch_size", H5T_NATIVE_INT32, s.batch_size);
    w.Attribute("learning_rate", H5T_NATIVE_DOUBLE, s.learning_rate);
    w.Attribute("learning_rate_decay", H5T_NATIVE_DOUBLE, s.learning_rate_decay);
    w.Attribute("beta1", H5T_NATIVE_DOUBLE, s.beta1);
    w.Attribute("beta2", H5T_NATIVE_DOUBLE, s.beta2);
    w.Attribute("adam_epsilon", H5T_NATIVE_DOUBLE, s.adam_epsilon);
    w.Attribute("clip_norm", H5T_NATIVE_DOUBLE, s.clip_norm);
    w.Attribute("patience", H5T_NATIVE_INT32, s.patience);
    w.Attribute("seed", H5T_NATIVE_UINT64, s.seed);
    h5::Handle group(w.Check(H5Gcreate2(file.get(), "/initial_model", H5P_DEFAULT, H5P_DEFAULT,
                                        H5P_DEFAULT),
                             "group '/initial_model'", "H5Gcreate2"),
                     H5Gclose);
    WriteLstmModel(initial, group.get(), path + ":/initial_model", false);
    group.Close();
    w.Check(file.Close(), "file", "H5Fclose");
  }
  const std::string failure = CommitAtomically(temp, path);
  if (!failure.empty()) throw std::runtime_error(failure);
}

int Run(int argc, char** argv) {
  CLI::App app(
      "Export the agent-episodes 'endocp train' trains on (each agent's frame: position and\n"
      "kinematic increment of the agent and of every other agent, per row), with the\n"
      "trainer's seeded train/validation split, its normalisation and its initial weights,\n"
      "plus a held-out test range, into one HDF5 file for a peer implementation\n"
      "(bench/peers/torch_lstm.py). Options that 'endocp train' shares have its meaning and\n"
      "default. Layout: docs/file_format.md, 'LSTM sequence exports'.\n"
      "Example: export_lstm_sequences --data sim.h5 --episodes 0 800 --test-episodes 800 1000 "
      "--hidden 32 --out seq.h5",
      "export_lstm_sequences");
  TrainingDataSettings data;
  std::pair<int64_t, int64_t> episodes{0, -1}, test{-1, -1};
  LstmTrainSettings s;
  s.model.hidden = 32;
  s.threads = 1;
  int neighbours = -1;
  std::string out;
  app.add_option("--data", data.paths, "HDF5 file(s) written by endocp simulate, read as one")->required()->check(CLI::ExistingFile);
  app.add_option("--episodes", episodes, "Episodes A B (A ≤ e < B) for training and validation; "
                 "B = -1: to the end")->capture_default_str();
  app.add_option("--test-episodes", test, "Held-out episodes A B (disjoint from --episodes); "
                 "omit for none");
  app.add_option("--layers", s.model.num_layers, "LSTM layers")->capture_default_str()
      ->check(CLI::Range(1, kLstmMaxLayers));
  app.add_option("--hidden", s.model.hidden, "Hidden units per layer")->capture_default_str()
      ->check(CLI::Range(1, kLstmMaxHidden));
  app.add_option("--neighbours", neighbours, "Nearest other agents in the features; -1 = N-1")
      ->capture_default_str()->check(CLI::Range(-1, kLstmMaxNeighbours));
  app.add_option("--horizon", s.horizon, "Prediction horizon H [steps]")->capture_default_str()
      ->check(CLI::Range(1, kMaxPredictionHorizon));
  app.add_option("--epochs", s.epochs, "Maximum epochs (recorded for the peer)")->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  app.add_option("--batch", s.batch_size, "Agent-episodes per mini-batch (recorded)")
      ->capture_default_str()->check(CLI::PositiveNumber);
  app.add_option("--lr", s.learning_rate, "Adam step size in the first epoch (recorded)")
      ->capture_default_str()->check(CLI::PositiveNumber);
  app.add_option("--lr-decay", s.learning_rate_decay, "Step size factor per epoch (recorded)")
      ->capture_default_str()->check(CLI::Range(1e-9, 1.0));
  app.add_option("--patience", s.patience, "Epochs without improvement before stopping (recorded)")
      ->capture_default_str()->check(CLI::PositiveNumber);
  app.add_option("--val-fraction", s.validation_fraction, "Share of episodes for validation")
      ->capture_default_str()->check(CLI::Range(0.0, 0.999));
  app.add_option("--seed", s.seed, "Seed of the split and the initial weights")->capture_default_str();
  app.add_option("--out", out, "Output HDF5 file (written atomically)")->required();
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? 0 : 2;
  }
  if (test.first >= 0 && !(test.first >= episodes.second && episodes.second >= 0) &&
      !(test.second >= 0 && test.second <= episodes.first)) {
    fmt::print(stderr, "export_lstm_sequences: --test-episodes {} {} overlaps --episodes {} {}\n",
               test.first, test.second, episodes.first, episodes.second);
    return 2;
  }
  try {
    data.episode_begin = episodes.first;
    data.episode_end = episodes.second;
    H5TrajectorySource source(data);
    int max_others = 0;
    for (int64_t i = 0; i < source.size(); ++i) max_others = std::max(max_others, source.num_agents(i) - 1);
    s.model.neighbours = neighbours >= 0 ? neighbours : std::min(max_others, kLstmMaxNeighbours);
    LstmTrainer trainer(source, s);
    Export ex;
    AddEpisodes(source, trainer.train_episodes(), kTrain, "training", ex);
    AddEpisodes(source, trainer.validation_episodes(), kValidation, "validation", ex);
    int64_t test_episodes = 0;
    if (test.first >= 0) {
      TrainingDataSettings held_out = data;
      held_out.episode_begin = test.first;
      held_out.episode_end = test.second;
      H5TrajectorySource test_source(held_out);
      std::vector<int64_t> all(test_source.size());
      for (int64_t i = 0; i < test_source.size(); ++i) all[i] = i;
      AddEpisodes(test_source, all, kTest, "test", ex);
      test_episodes = test_source.size();
    }
    WriteExport(out, ex, s, trainer.model());
    fmt::print("{}: {} train, {} validation, {} test episodes; {} agent-episodes, {} rows, "
               "{} training windows (H = {})\n",
               out, trainer.train_episodes().size(), trainer.validation_episodes().size(),
               test_episodes, ex.split.size(), ex.offset.back(), trainer.train_windows(), s.horizon);
  } catch (const std::exception& e) {
    fmt::print(stderr, "export_lstm_sequences: {}\n", e.what());
    return 1;
  }
  return 0;
}

}  // namespace
}  // namespace endocp

int main(int argc, char** argv) { return endocp::Run(argc, argv); }
