// Crash-safe progress of a long run: a directory "<out>.parts/" beside the output holding
// one HDF5 file per completed unit of work (a chunk of episodes, an episode set, a trained
// predictor) and a manifest naming the configuration and code that made them.
//
// Each unit file is written under a temporary name, fsynced and atomically renamed (by
// H5Output::Commit), so after a SIGKILL at any moment every unit file that exists is
// complete; at most the units in flight are lost. `--resume` reopens the journal, checks
// that the configuration and the code are the same, and the run skips (replays) the units
// already there. The final output is built from the same records in the same order either
// way, so it is byte-identical to an uninterrupted run. Layout: docs/file_format.md.
//
// One writer per output: the journal holds an advisory lock (flock) on its directory from
// before the directory appears until the run ends, and records its owner (pid, host) in
// "owner.txt". A second run, or a --resume, of the same output while the owner lives is
// refused and names the owner; the lock of a killed process is released by the kernel, so
// a dead run never blocks a resume. Stale temporary files are deleted only under the lock.
//
// The journal deletes only what it made: its manifest, owner and token files, its unit
// files (names of the kinds UnitPath accepts) and their temporaries, each only as a
// regular file. A resume refuses a directory that holds anything else, naming it, and a
// journal directory that is a symbolic link is refused before anything is read from it.
// Temporary files are created exclusively under unpredictable names (common/atomic_file.h).
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <utility>
#include <vector>

namespace endocp {

class RunJournal {
 public:
  // An input file the run reads, which must hold the same bytes on resume (the same path
  // with other content is another run).
  struct InputFile {
    std::string option;  // the option that names it, e.g. "--model"
    std::string path;
  };
  // What must match for a resume: the code version, the effective configuration and the
  // content of every input file (by FileDigest).
  struct Identity {
    Identity(std::string v, std::string config, std::vector<InputFile> files = {})
        : version(std::move(v)), config_text(std::move(config)), inputs(std::move(files)) {}
    std::string version;      // endocp version and commit
    std::string config_text;  // provenance TOML (no thread count, no output path)
    std::vector<InputFile> inputs;
  };

  // 64-bit digest of a file's bytes: HashChain (common/random.h) seeded with the size, over
  // its little-endian 8-byte words (the last one zero-padded). Not cryptographic: it tells
  // an edited or replaced file from the original. std::runtime_error when it cannot be read.
  static uint64_t FileDigest(const std::string& path);

  // Creates the journal of `output_path` and locks it. A journal another live process
  // holds is an error (std::invalid_argument naming its pid and host). Without `resume`,
  // a journal left by an earlier run is an error (std::invalid_argument: "rerun with
  // --resume or delete …"). With `resume`, an existing journal must have the same identity
  // (std::invalid_argument naming the first option, or the input file, that differs); a missing one is created (nothing to
  // skip). Stale temporary files of killed writers are removed. WriteFailure when the
  // system refuses a write for lack of room (a full disk, a file-size limit), else
  // std::runtime_error for I/O failures; a failed start leaves nothing behind.
  static std::unique_ptr<RunJournal> Open(const std::string& output_path,
                                          const Identity& identity, bool resume);
  // The journal of `output_path` that another process of the same run (MPI rank 0) holds:
  // no lock, no identity check, nothing created; UnitPath and Has work, and units written
  // through it are committed as the holder's are. Remove is the holder's, so it is refused.
  static std::unique_ptr<RunJournal> Attach(const std::string& output_path);
  // "<output_path>.parts", the directory of the journal of `output_path`.
  static std::string DirectoryFor(const std::string& output_path);
  ~RunJournal();  // releases the lock
  RunJournal(const RunJournal&) = delete;
  RunJournal& operator=(const RunJournal&) = delete;

  const std::string& directory() const { return dir_; }
  bool resumed() const { return resumed_; }  // an earlier run's journal was reopened
  // Path of unit `name`, in the namespace set by set_unit_prefix; the unit is complete iff
  // the file exists (a regular file, not a link). A name is "[s<digits>.]<kind>…" of the
  // characters [A-Za-z0-9_.-], its kind one of "episodes.", "set.", "predictor.",
  // "checkpoint"; any other name is std::invalid_argument.
  std::string UnitPath(const std::string& name) const;
  bool Has(const std::string& name) const;
  // Prepended to every unit name from now on (UnitPath, Has): one namespace of units per
  // part of a run, e.g. "s7." for seed 7 of `reproduce --seeds`. Empty (the default) = none.
  void set_unit_prefix(std::string prefix) { unit_prefix_ = std::move(prefix); }
  // For a run whose processes share the journal: the holder writes `token` (one line) to
  // the journal's file "ranks.txt" (atomically), and every process checks that it reads
  // the same token there, which it cannot if the directory it sees is not the holder's.
  void WriteToken(const std::string& token) const;
  bool ShowsToken(const std::string& token) const;
  // Deletes the journal's own files (by name and kind: never a link, a directory or a file
  // of another name) and then the directory, once the final output is committed
  // (std::logic_error on an attached journal). Returns "" when the directory is gone, else a
  // warning naming what someone else put there, which is left in place with the directory.
  [[nodiscard]] std::string Remove();

 private:
  RunJournal() = default;
  // Locks the existing directory dir_, or throws std::invalid_argument naming its owner.
  void LockExisting();
  // Checks an existing journal's identity, deletes stale temporaries, records the owner.
  void Reopen(const Identity& identity, const std::string& output_path);
  std::string dir_;
  std::string unit_prefix_;
  int lock_fd_ = -1;  // open descriptor of the directory, holding the flock
  bool resumed_ = false;
  bool removed_ = false;
  bool attached_ = false;
};

}  // namespace endocp
