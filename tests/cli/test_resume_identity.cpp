// What --resume accepts. A run is interrupted (Ctrl-C once its first journal unit is
// committed: timed by the run's progress, not by the clock), then resumed with one option
// changed at a time, or with an input file that has the same path and other bytes. Each
// such resume must exit 2 naming that option or file, and leave the journal as it was; a
// resume that changes only what cannot change the output (--threads) must then complete to
// the bytes of a clean run. One table per command: a new option is one line.
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <csignal>
#include <filesystem>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "tests/scratch.h"

namespace {

using namespace endocp::test;  // CommandResult, Endocp, ReadFile, ScratchDirTest
using ::testing::HasSubstr;
namespace fs = std::filesystem;

// (option, value) pairs; a flag has the value "".
using Options = std::vector<std::pair<std::string, std::string>>;

// `base` with each of `changes` replacing the option of the same name (or added), as
// arguments.
std::string Args(Options base, const Options& changes = {}) {
  for (const auto& c : changes) {
    bool replaced = false;
    for (auto& o : base)
      if (o.first == c.first) o.second = c.second, replaced = true;
    if (!replaced) base.push_back(c);
  }
  std::string args;
  for (const auto& [name, value] : base) args += " " + name + (value.empty() ? "" : " '" + value + "'");
  return args;
}

// Whether `out`'s journal holds a committed unit (an .h5 file; temporaries end otherwise).
bool HasUnit(const std::string& out) {
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(out + ".parts", ec))
    if (e.path().extension() == ".h5") return true;
  return false;
}

// Runs `endocp <args>`, sends it SIGINT as soon as the journal of `out` holds a unit, and
// returns its exit status (130 for the clean stop; 0 if it ended first).
int InterruptAfterFirstUnit(const std::string& args, const std::string& out) {
  const pid_t pid = fork();
  if (pid == 0) {
    const std::string cmd = "exec " + std::string(ENDOCP_BINARY) + " " + args + " >/dev/null 2>&1";
    execl("/bin/sh", "sh", "-c", cmd.c_str(), static_cast<char*>(nullptr));
    _exit(127);
  }
  int status = 0;
  const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(300);
  while (waitpid(pid, &status, WNOHANG) == 0) {
    if (HasUnit(out) || std::chrono::steady_clock::now() > until) {
      kill(pid, SIGINT);
      waitpid(pid, &status, 0);
      break;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
}

// One option changed on resume, and the key the refusal must name.
struct Change {
  std::string option;
  std::string value;
  std::string key;  // as the configuration prints it
};

class ResumeIdentity : public ScratchDirTest {
 protected:
  // Interrupts `command base --out out`, checks that each change is refused (exit 2, the key
  // named) and that `accepted` then resumes to the bytes of a clean run.
  void ExpectRefusalsThenResume(const std::string& command, const Options& base,
                                const std::vector<Change>& changes,
                                const Options& accepted) {
    const std::string out = Path("int.h5");
    const std::string clean_out = Path("clean.h5");
    const CommandResult clean = Endocp(command + Args(base) + " --out " + clean_out);
    ASSERT_EQ(clean.code, 0) << clean.output;
    ASSERT_EQ(InterruptAfterFirstUnit(command + Args(base) + " --out " + out, out), 130);
    ASSERT_TRUE(fs::exists(out + ".parts/manifest.txt"));
    for (const Change& c : changes) {
      const CommandResult r =
          Endocp(command + Args(base, {{c.option, c.value}}) + " --out " + out + " --resume");
      EXPECT_EQ(r.code, 2) << c.option << " " << c.value << ":\n" << r.output;
      EXPECT_THAT(r.output, HasSubstr("--resume refused")) << c.option;
      EXPECT_THAT(r.output, HasSubstr("this one '" + c.key + " = ")) << c.option;
      EXPECT_FALSE(fs::exists(out)) << c.option;
    }
    RefuseChangedInputs(command, base, out);
    const CommandResult resumed =
        Endocp(command + Args(base, accepted) + " --out " + out + " --resume");
    ASSERT_EQ(resumed.code, 0) << resumed.output;
    EXPECT_THAT(resumed.output, HasSubstr("resum"));
    EXPECT_TRUE(ReadFile(clean_out) == ReadFile(out))
        << "resumed with" << Args(accepted) << ", the output differs from a clean run";
  }

  // Per command: input files replaced by other bytes, each refused, then restored.
  struct InputSwap {
    std::string option;     // e.g. "--model"
    std::string path;       // the file the run reads
    std::string other;      // a file with other content
  };
  std::vector<InputSwap> swaps_;

  void RefuseChangedInputs(const std::string& command, const Options& base, const std::string& out) {
    for (const InputSwap& s : swaps_) {
      const std::string saved = s.path + ".saved";
      fs::copy_file(s.path, saved, fs::copy_options::overwrite_existing);
      fs::copy_file(s.other, s.path, fs::copy_options::overwrite_existing);
      const CommandResult r = Endocp(command + Args(base) + " --out " + out + " --resume");
      EXPECT_EQ(r.code, 2) << s.option << ":\n" << r.output;
      EXPECT_THAT(r.output, HasSubstr("the input file of " + s.option + " ('" + s.path + "')"))
          << r.output;
      fs::copy_file(saved, s.path, fs::copy_options::overwrite_existing);
    }
  }

  // A small training data file and a one-epoch model trained on it with `seed`.
  void MakeDataAndModel(const std::string& data, const std::string& model, int seed) {
    if (!fs::exists(data)) {
      ASSERT_EQ(Endocp("simulate --episodes 30 --seed 3 --no-progress --out " + data).code, 0);
    }
    const CommandResult r = Endocp("train --data " + data + " --epochs 1 --hidden 4 --layers 1 " +
                                   "--seed " + std::to_string(seed) + " --no-progress --out " + model);
    ASSERT_EQ(r.code, 0) << r.output;
  }
};

TEST_F(ResumeIdentity, SimulateRefusesEveryChangedOptionAndAcceptsOtherThreads) {
  const Options base = {{"--episodes", "160"},          {"--seed", "5"},
                        {"--checkpoint-episodes", "10"}, {"--threads", "1"},
                        {"--q", "0.2"},                  {"--fault-solve-fail", "0.01"},
                        {"--no-progress", ""}};
  const std::vector<Change> changes = {
      {"--q", "0.3", "q"},
      {"--q-agent", "1=0.4", "q-agent"},
      {"--agents", "3", "agents"},
      {"--solver", "ipopt", "solver"},
      {"--fault-solve-fail", "0.02", "fault-solve-fail"},
      {"--fault-solve-nan", "0.01", "fault-solve-nan"},
      {"--fault-predictor-nan", "0.01", "fault-predictor-nan"},
      {"--fault-seed", "9", "fault-seed"},
      {"--seed", "6", "seed"},
      {"--episodes", "161", "episodes"},
      {"--others-use-q", "", "others-use-q"},
      {"--deflate", "1", "deflate"},
  };
  // --checkpoint-episodes sets only how the work is cut into units: it may change too.
  ExpectRefusalsThenResume("simulate", base, changes,
                           {{"--threads", "2"}, {"--checkpoint-episodes", "7"}});
}

// ACI's per-episode columns are stored, so its checkpoints replay to a clean run's bytes.
TEST_F(ResumeIdentity, SimulateWithAciRefusesOtherAciOptionsAndAcceptsOtherThreads) {
  const Options base = {{"--episodes", "120"},          {"--seed", "5"},
                        {"--checkpoint-episodes", "10"}, {"--threads", "1"},
                        {"--aci", ""},                   {"--aci-window", "20"},
                        {"--aci-cap", "2"},              {"--no-progress", ""}};
  const std::vector<Change> changes = {
      {"--aci-eta", "0.1", "aci-eta"},
      {"--aci-window", "10", "aci-window"},
      {"--aci-cap", "3", "aci-cap"},
      {"--aci-epsilon", "0.2", "aci-epsilon"},
  };
  ExpectRefusalsThenResume("simulate", base, changes,
                           {{"--threads", "2"}, {"--checkpoint-episodes", "7"}});
}

TEST_F(ResumeIdentity, AShardRefusesAnotherRangeAndAcceptsOtherThreads) {
  const Options base = {{"--episodes", "200"},          {"--episode-range", "40:150"},
                        {"--seed", "5"},                {"--checkpoint-episodes", "10"},
                        {"--threads", "1"},             {"--no-progress", ""}};
  const std::vector<Change> changes = {
      {"--episode-range", "40:140", "episode-range"},
      {"--episode-range", "30:150", "episode-range"},
      {"--episodes", "201", "episodes"},
  };
  ExpectRefusalsThenResume("simulate", base, changes, {{"--threads", "2"}});
}

TEST_F(ResumeIdentity, SimulateRefusesAnotherModelFileUnderTheSamePath) {
  const std::string model = Path("model.h5");
  ASSERT_NO_FATAL_FAILURE(MakeDataAndModel(Path("data.h5"), model, 1));
  ASSERT_NO_FATAL_FAILURE(MakeDataAndModel(Path("data.h5"), Path("other_model.h5"), 2));
  ASSERT_FALSE(ReadFile(model) == ReadFile(Path("other_model.h5")));
  swaps_ = {{"--model", model, Path("other_model.h5")}};
  const Options base = {{"--episodes", "120"},          {"--seed", "5"},
                        {"--checkpoint-episodes", "5"}, {"--threads", "1"},
                        {"--predictor", "lstm"},        {"--model", model},
                        {"--no-progress", ""}};
  ExpectRefusalsThenResume("simulate", base, {{"--seed", "6", "seed"}},
                           {{"--threads", "2"}});
}

TEST_F(ResumeIdentity, TrainRefusesEveryChangedOptionAndOtherDataAndAcceptsOtherThreads) {
  const std::string data = Path("data.h5");
  ASSERT_EQ(Endocp("simulate --episodes 40 --seed 3 --no-progress --out " + data).code, 0);
  ASSERT_EQ(Endocp("simulate --episodes 40 --seed 4 --no-progress --out " + Path("other.h5")).code, 0);
  swaps_ = {{"--data", data, Path("other.h5")}};
  const Options base = {{"--data", data},    {"--epochs", "6"},    {"--hidden", "8"},
                        {"--layers", "1"},   {"--patience", "100"}, {"--threads", "1"},
                        {"--no-progress", ""}};
  const std::vector<Change> changes = {
      {"--epochs", "7", "epochs"},        {"--hidden", "9", "hidden"},
      {"--seed", "2", "seed"},            {"--lr", "0.002", "lr"},
      {"--episodes", "0:30", "episodes"}, {"--neighbours", "0", "neighbours"},
      {"--horizon", "5", "horizon"},      {"--data", Path("other.h5"), "data"},
  };
  ExpectRefusalsThenResume("train", base, changes, {{"--threads", "2"}});
}

TEST_F(ResumeIdentity, ReproduceRefusesEveryChangedOptionAndAcceptsOtherThreads) {
  const Options base = {{"--tune-episodes", "40"}, {"--cal-episodes", "40"},
                        {"--iteration-cal", "20"}, {"--iteration-tune", "10"},
                        {"--test-episodes", "10"}, {"--train-epochs", "1"},
                        {"--train-hidden", "4"},   {"--train-layers", "1"},
                        {"--eps", "0.3"},          {"--delta", "0.2"},
                        {"--max-iterations", "1"}, {"--threads", "1"},
                        {"--no-progress", ""},     {"--no-report", ""}};
  const std::vector<Change> changes = {
      {"--agents", "3", "agents"},          {"--solver", "ipopt", "solver"},
      {"--eps", "0.25", "eps"},             {"--seed", "2", "seed"},
      {"--train-hidden", "5", "train-hidden"}, {"--methods", "ncp", "methods"},
      {"--others-use-q", "", "others-use-q"},  {"--gamma-icp", "0.5", "gamma-icp"},
      {"--aci-eta", "0.1", "aci-eta"},         {"--aci-window", "10", "aci-window"},
  };
  ExpectRefusalsThenResume("reproduce", base, changes, {{"--threads", "2"}});
}

}  // namespace
