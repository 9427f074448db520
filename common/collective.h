// The processes of one run and the few collective operations the commands need, so that the
// libraries can run data-parallel over several processes (MPI ranks) without knowing MPI.
// A run without mpirun has one process: SerialCollective, whose operations are copies.
// The MPI implementation is in cluster/ (cluster/mpi_collective.h).
//
// Every operation is collective: every process calls it, in the same order, with the same
// sizes. Sums are never taken by the transport (MPI_Allreduce's summation order is not
// fixed): the data are gathered and each process adds them in a fixed order itself, so the
// result is bit-identical whatever the number of processes.
#pragma once

#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

namespace endocp {

class Collective {
 public:
  virtual ~Collective() = default;
  virtual int rank() const = 0;  // this process, 0 … size − 1
  virtual int size() const = 0;  // processes in the run (1 without mpirun)
  bool distributed() const { return size() > 1; }

  // In place: process r's part is bytes [offsets[r], offsets[r+1]) of `data` (size() + 1
  // offsets); on return every process holds every part. Parts may be empty.
  virtual void AllGather(void* data, const std::vector<int64_t>& offsets) = 0;
  // `bytes` of process `root` replaces `bytes` on every other process.
  virtual void Broadcast(std::string& bytes, int root) = 0;
  // True on every process iff `flag` is true on at least one.
  virtual bool AnyOf(bool flag) = 0;
  // A short name of this process for messages: "rank 2 of 3 on host h" (empty if serial).
  virtual std::string Describe() const = 0;
  // Collective operations this process has made so far (0: nothing exchanged yet, so an
  // error every rank meets while parsing the same command line is met by all alike).
  virtual int64_t operations() const = 0;
};

// One process: nothing to exchange.
class SerialCollective final : public Collective {
 public:
  int rank() const override { return 0; }
  int size() const override { return 1; }
  void AllGather(void*, const std::vector<int64_t>&) override {}
  void Broadcast(std::string&, int) override {}
  bool AnyOf(bool flag) override { return flag; }
  std::string Describe() const override { return {}; }
  int64_t operations() const override { return 0; }
};

// Every process's `text`, in rank order, on every process (two AllGathers: sizes, bytes).
inline std::vector<std::string> GatherStrings(Collective& c, const std::string& text) {
  const int n = c.size();
  std::vector<int64_t> sizes(n, 0);
  sizes[c.rank()] = static_cast<int64_t>(text.size());
  std::vector<int64_t> offsets(n + 1);
  for (int r = 0; r <= n; ++r) offsets[r] = r * static_cast<int64_t>(sizeof(int64_t));
  c.AllGather(sizes.data(), offsets);
  offsets[0] = 0;
  for (int r = 0; r < n; ++r) offsets[r + 1] = offsets[r] + sizes[r];
  std::string all(static_cast<size_t>(offsets[n]), '\0');
  all.replace(static_cast<size_t>(offsets[c.rank()]), text.size(), text);
  c.AllGather(all.data(), offsets);
  std::vector<std::string> out(n);
  for (int r = 0; r < n; ++r) out[r] = all.substr(offsets[r], sizes[r]);
  return out;
}

// The block of `count` items that process `rank` of `size` takes: [first, last), contiguous,
// in order, sizes differing by at most one (the first count % size blocks are larger).
struct Block {
  int64_t first = 0, last = 0;
};
inline Block BlockOf(int64_t count, int rank, int size) {
  return {count * rank / size, count * (rank + 1) / size};
}

// An error every process of a distributed run throws at once (one rank's failure shared
// with all by AgreeOnOutcome, or rank 0's refusal broadcast): every process exits with
// `code` and only rank 0 prints it.
struct AgreedError : std::runtime_error {
  AgreedError(int exit_code, const std::string& what) : std::runtime_error(what), code(exit_code) {}
  int code;
};

// The outcome every process must agree on after its share of some work: `failure` is this
// process's error ("" if none), `cancelled` whether it was interrupted. Throws AgreedError
// (exit 1) on every process if any failed, naming each failed rank and its message; returns
// whether any process was cancelled. With one process it throws nothing and returns
// `cancelled` (a serial caller rethrows its own error itself).
inline bool AgreeOnOutcome(Collective& c, const std::string& failure, bool cancelled) {
  if (!c.distributed()) return cancelled;
  const std::vector<std::string> all = GatherStrings(c, (cancelled ? "c" : "-") + failure);
  std::string failures;
  bool any_cancelled = false;
  for (int r = 0; r < c.size(); ++r) {
    any_cancelled = any_cancelled || all[r][0] == 'c';
    if (all[r].size() > 1)
      failures += (failures.empty() ? "" : "; ") + std::string("rank ") + std::to_string(r) +
                  " of " + std::to_string(c.size()) + ": " + all[r].substr(1);
  }
  if (!failures.empty()) throw AgreedError(1, failures);
  return any_cancelled;
}

// The exit status of a failure for the processes of a run: 2 for bad input
// (std::invalid_argument), 1 for anything else. RunOnRoot's default classifier.
inline int ExitCodeOf(const std::exception& e) {
  return dynamic_cast<const std::invalid_argument*>(&e) != nullptr ? 2 : 1;
}

// Runs `work` on process `root` alone (rank 0 writes a file, commits a unit, removes the
// journal), and makes every process end alike: an exception of `work` is rethrown as it is
// with one process, and with several is thrown on every process as AgreedError with
// `exit_code(e)` and e's message (rank 0 prints it). The other processes wait in the
// broadcast; nothing else is exchanged. Not for work that other processes take part in.
template <class Work, class Code = int (*)(const std::exception&)>
void RunOnRoot(Collective& c, Work&& work, Code&& exit_code = ExitCodeOf, int root = 0) {
  if (!c.distributed()) {
    work();
    return;
  }
  std::string outcome;  // "" = done, else "<exit code> <message>"
  if (c.rank() == root) {
    try {
      work();
    } catch (const AgreedError& e) {
      outcome = std::to_string(e.code) + " " + e.what();
    } catch (const std::exception& e) {
      outcome = std::to_string(exit_code(e)) + " " + e.what();
    }
  }
  c.Broadcast(outcome, root);
  if (outcome.empty()) return;
  const size_t space = outcome.find(' ');
  throw AgreedError(std::stoi(outcome.substr(0, space)), outcome.substr(space + 1));
}

}  // namespace endocp
