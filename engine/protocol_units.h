// The units of a protocol run (engine/protocol.h): every episode set and every trained
// predictor, each computed once, committed to the run's journal as soon as it is complete,
// and read back instead of computed again when a resumed run finds it there. Each unit is
// deterministic, so a resumed run gives the same result as an uninterrupted one.
#pragma once

#include <atomic>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "common/collective.h"
#include "engine/episode_sets.h"
#include "engine/protocol.h"

namespace endocp {

class RunJournal;

namespace protocol {

// Thrown through the protocol when `cancel` stops a unit: the run ends, the journal keeps
// the completed units.
struct Cancelled {};

// A training set keeps its states for a predictor; a test set draws the shared test
// scenarios; training and calibration sets draw their own (SetId of their name).
enum class SetRole { kTraining, kCalibration, kTest };

// One episode set: `episodes` episodes of the policy π(q) with `predictor`.
struct SetSpec {
  std::string name;  // "icp/iter_2/cal": run-file group /sets/<name>, journal unit set.<name>
  SetRole role = SetRole::kCalibration;
  int64_t episodes = 0;
  std::vector<double> q;         // (N, H) radii [m]
  PredictorSettings predictor;
  std::string description;       // the set's HDF5 description
  bool ignore_others = false;    // agents plan without collision constraints (ISCP iteration 0)
  bool aci = false;              // radii from ACI online (ProtocolSettings::aci), q unused
};

// What the protocol keeps of a set in memory.
struct SetData {
  std::string path;  // run-file group
  std::vector<EpisodeSummary> episodes;
  std::vector<Trajectory> trajectories;  // only for training sets
};

// A unit the run file holds: group `src` of the journal's file `file` goes to `dst`.
struct UnitCopy {
  std::string file, src, dst;
};

// What the units of a run did, for its result.
struct UnitCounts {
  int64_t episodes_simulated = 0;  // by this invocation, over every process
  int64_t units_resumed = 0;       // read back from the journal
  double training_time_s = 0;
};

class ProtocolUnits {
 public:
  // Every process of a distributed run makes the same calls: each set is simulated in
  // blocks over `processes` and each training is data-parallel over them (rank 0 commits).
  ProtocolUnits(const ProtocolSettings& settings, RunJournal& journal,
                const ProtocolObserver& observer, const std::atomic<bool>* cancel,
                Collective& processes);

  // Set `spec` from the journal if it holds it, else simulated and committed to it.
  // Throws Cancelled when interrupted.
  SetData RunSet(const SetSpec& spec);
  // Predictor `name` from the journal if it holds it, else trained on the states of `sets`
  // and committed to it. Throws Cancelled when interrupted.
  PredictorSettings Train(const std::string& name, const std::vector<const SetData*>& sets);

  // The units asked for so far, in order: the run file's copies of them.
  const std::vector<UnitCopy>& copies() const { return copies_; }
  const UnitCounts& counts() const { return counts_; }

  void Log(const std::string& line) const {
    if (obs_.log) obs_.log(line);
  }

 private:
  bool Held(const std::string& unit);
  EpisodeSettings SetEpisodes(const SetSpec& spec) const;
  SetData SimulateSet(const SetSpec& spec, const std::string& unit, const std::string& file,
                      SetData data, bool keep_states);
  SetData ReadSet(const std::string& file, SetData data, bool keep_states, bool resumed = true);
  std::shared_ptr<LstmModel> TrainPredictor(const std::string& name, const std::string& file,
                                            const std::vector<const SetData*>& sets);

  const ProtocolSettings& s_;
  RunJournal& journal_;
  const ProtocolObserver& obs_;
  const std::atomic<bool>* cancel_;
  Collective& ranks_;
  const int n_;
  std::vector<UnitCopy> copies_;
  UnitCounts counts_;
};

}  // namespace protocol
}  // namespace endocp
