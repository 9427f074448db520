// What a new user meets first (issue 30): one message and one exit status for a missing
// input, repeated calibration or training data refused, typos answered with a suggestion in
// the one error style, files of the wrong kind named for what they are, and options that
// would be ignored refused. Each test fails on the behaviour it replaces.
#include <sys/stat.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <string>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "tests/scratch.h"

namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;
using ::testing::Not;
using endocp::test::CommandResult;
using endocp::test::Endocp;

class Newcomer : public endocp::test::ScratchDirTest {
 protected:
  // A small simulate file; `extra` adds options (another seed, a range).
  std::string Simulate(const std::string& name, const std::string& extra = "") const {
    const std::string out = Path(name);
    const CommandResult r = Endocp("simulate --episodes 12 --no-progress --quiet --out '" + out +
                                   "' " + extra);
    EXPECT_EQ(r.code, 0) << r.output;
    return out;
  }
};

// The old behaviour: exit 2 from calibrate ("File does not exist"), 1 from train (HDF5's
// own errno text), 2 from plot, and verify called a missing file DAMAGED, exit 1.
TEST_F(Newcomer, AMissingInputFileIsOneMessageAndExitTwoInEveryCommand) {
  const std::string model = Path("model.h5");
  const std::string missing = Path("missing.h5");
  const struct {
    const char* command;
    std::string args;
  } cases[] = {
      {"calibrate", "calibrate --in '" + missing + "'"},
      {"train", "train --data '" + missing + "' --epochs 1 --out '" + model + "'"},
      {"simulate", "simulate --predictor lstm --model '" + missing + "' --episodes 2 --out '" +
                       Path("s.h5") + "'"},
      {"plot", "plot '" + missing + "' --out '" + Path("figs") + "'"},
      {"verify", "verify '" + missing + "'"},
      {"merge", "merge '" + missing + "' --out '" + Path("m.h5") + "'"},
  };
  for (const auto& c : cases) {
    SCOPED_TRACE(c.args);
    const CommandResult r = Endocp(c.args);
    EXPECT_EQ(r.code, 2) << r.output;
    EXPECT_THAT(r.output, HasSubstr(std::string("endocp ") + c.command + ": error: "));
    EXPECT_THAT(r.output, HasSubstr("'" + missing + "' does not exist"));
    EXPECT_THAT(r.output, Not(HasSubstr("DAMAGED")));
    EXPECT_THAT(r.output, Not(HasSubstr("errno")));
  }
  EXPECT_EQ(std::distance(fs::directory_iterator(dir_), fs::directory_iterator()), 0)
      << "a refused command left a file";
}

// The old behaviour: `calibrate --in a.h5 a.h5` reported K = 24 from 12 distinct episodes.
TEST_F(Newcomer, CalibrationAndTrainingDataThatRepeatEpisodesAreRefused) {
  const std::string a = Simulate("a.h5");
  const std::string copy = Path("copy.h5");
  fs::copy_file(a, copy);
  const std::string link = Path("link.h5");
  ASSERT_EQ(::link(a.c_str(), link.c_str()), 0);
  const std::string again = Simulate("again.h5");  // the same command run twice
  const struct {
    std::string inputs;
    std::string says;
  } repeated[] = {
      {"'" + a + "' '" + a + "'", "'" + a + "' is given twice"},
      {"'" + a + "' '" + link + "'", "are one file under two names"},
      {"'" + a + "' '" + copy + "'", "hold the same episodes [0, 12) of one run (seed 1"},
      {"'" + a + "' '" + again + "'", "hold the same episodes [0, 12)"},
  };
  for (const auto& c : repeated) {
    SCOPED_TRACE(c.inputs);
    const CommandResult cal = Endocp("calibrate --in " + c.inputs);
    EXPECT_EQ(cal.code, 2) << cal.output;
    EXPECT_THAT(cal.output, HasSubstr("--in: "));
    EXPECT_THAT(cal.output, HasSubstr(c.says));
    EXPECT_THAT(cal.output, HasSubstr("exchangeability"));
    const std::string model = Path("model.h5");
    const CommandResult train =
        Endocp("train --epochs 1 --hidden 4 --layers 1 --out '" + model + "' --data " + c.inputs);
    EXPECT_EQ(train.code, 2) << train.output;
    EXPECT_THAT(train.output, HasSubstr("--data: "));
    EXPECT_THAT(train.output, HasSubstr(c.says));
    EXPECT_FALSE(fs::exists(model));
  }
  // Distinct episodes pass: another seed, and the two shards of one run.
  const std::string other = Simulate("other.h5", "--seed 2");
  const CommandResult two_seeds = Endocp("calibrate --json --in '" + a + "' '" + other + "'");
  EXPECT_EQ(two_seeds.code, 0) << two_seeds.output;
  EXPECT_THAT(two_seeds.output, HasSubstr("\"K\": 24"));
  const std::string s1 = Simulate("s1.h5", "--episode-range 0:5");
  const std::string s2 = Simulate("s2.h5", "--episode-range 5:12");
  const CommandResult shards = Endocp("calibrate --json --in '" + s1 + "' '" + s2 + "'");
  EXPECT_EQ(shards.code, 0) << shards.output;
  EXPECT_THAT(shards.output, HasSubstr("\"K\": 12"));
  // A shard and the whole run overlap.
  const CommandResult overlap = Endocp("calibrate --in '" + a + "' '" + s2 + "'");
  EXPECT_EQ(overlap.code, 2) << overlap.output;
  EXPECT_THAT(overlap.output, HasSubstr("hold the same episodes [5, 12)"));
}

// The old behaviour: CLI11's "A subcommand is required", "The following arguments were not
// expected: 10 --episdoes" (last word first) and "expected an integer from
// -9223372036854775808 to 9223372036854775807" for a count that must be > 0.
TEST_F(Newcomer, TyposGetTheOneErrorStyleAndASuggestion) {
  const CommandResult command = Endocp("simulat --episodes 2");
  EXPECT_EQ(command.code, 2);
  EXPECT_THAT(command.output, HasSubstr("endocp: error: unknown command 'simulat' (did you mean "
                                        "'simulate'?)"));
  const CommandResult option = Endocp("simulate --episdoes 10");
  EXPECT_EQ(option.code, 2);
  EXPECT_THAT(option.output, HasSubstr("endocp simulate: error: unknown option '--episdoes'; did "
                                       "you mean '--episodes'?"));
  EXPECT_THAT(option.output, HasSubstr("Run 'endocp simulate --help'"));
  const CommandResult words = Endocp("calibrate --in a b --eps 0.1 extra");
  EXPECT_EQ(words.code, 2);
  EXPECT_THAT(words.output, HasSubstr("endocp calibrate: error: "));
  const CommandResult number = Endocp("simulate --episodes ten");
  EXPECT_EQ(number.code, 2);
  EXPECT_THAT(number.output, HasSubstr("endocp simulate: error: --episodes: expected an integer, "
                                       "got ten"));
  EXPECT_THAT(number.output, Not(HasSubstr("9223372036854775807")));
  const CommandResult none = Endocp("");
  EXPECT_EQ(none.code, 2);
  EXPECT_THAT(none.output, HasSubstr("endocp: error: a command is required: simulate, train"));
  EXPECT_EQ(std::distance(fs::directory_iterator(dir_), fs::directory_iterator()), 0);
}

// The old behaviour: `calibrate --in model.h5` called a model file "a file from an older
// endocp … simulate it again".
TEST_F(Newcomer, AModelFileGivenAsDataIsNamedForWhatItIs) {
  const std::string data = Simulate("a.h5");
  const std::string model = Path("model.h5");
  const CommandResult trained =
      Endocp("train --data '" + data + "' --epochs 1 --hidden 4 --layers 1 --quiet --out '" +
             model + "'");
  ASSERT_EQ(trained.code, 0) << trained.output;
  for (const std::string& args : {"calibrate --in '" + model + "'",
                                  "train --epochs 1 --out '" + Path("m2.h5") + "' --data '" +
                                      model + "'"}) {
    SCOPED_TRACE(args);
    const CommandResult r = Endocp(args);
    EXPECT_EQ(r.code, 2) << r.output;
    EXPECT_THAT(r.output, HasSubstr("a model file (endocp train wrote it), not an episode set"));
    EXPECT_THAT(r.output, Not(HasSubstr("older endocp")));
  }
}

// The old behaviour: a 2-agent model (one neighbour) ran under --agents 3 without a note.
TEST_F(Newcomer, AModelThatSeesFewerAgentsThanTheRunHasIsNoted) {
  const std::string data = Simulate("a.h5");
  const std::string model = Path("model.h5");
  ASSERT_EQ(Endocp("train --data '" + data + "' --epochs 1 --hidden 4 --layers 1 --quiet --out '" +
                   model + "'").code, 0);
  const std::string common = " --episodes 1 --no-progress --predictor lstm --model '" + model + "'";
  const CommandResult three = Endocp("simulate --agents 3" + common + " --out '" + Path("3.h5") + "'");
  ASSERT_EQ(three.code, 0) << three.output;
  EXPECT_THAT(three.output, HasSubstr("note: the model (--model) sees the nearest 1 of each "
                                      "agent's 2 other agents (it was trained with neighbours = 1)"));
  const CommandResult two = Endocp("simulate --agents 2" + common + " --out '" + Path("2.h5") + "'");
  ASSERT_EQ(two.code, 0) << two.output;
  EXPECT_THAT(two.output, Not(HasSubstr("note: the model")));
}

// The old behaviour: --model with the default cv predictor, and --q with --aci, were
// dropped without a word.
TEST_F(Newcomer, OptionsThatWouldBeIgnoredAreRefused) {
  const std::string data = Simulate("a.h5");
  const CommandResult model = Endocp("simulate --episodes 2 --model '" + data + "' --out '" +
                                     Path("s.h5") + "'");
  EXPECT_EQ(model.code, 2) << model.output;
  EXPECT_THAT(model.output, HasSubstr("--model: is read only by --predictor lstm"));
  const CommandResult aci = Endocp("simulate --episodes 2 --aci --q 0.4 --out '" + Path("s.h5") +
                                   "'");
  EXPECT_EQ(aci.code, 2) << aci.output;
  EXPECT_THAT(aci.output, HasSubstr("--q: is not used with --aci"));
  EXPECT_FALSE(fs::exists(Path("s.h5")));
}

// The old merge refused --quiet, which the README promises on every command, and printed a
// progress line only --no-progress silenced.
TEST_F(Newcomer, MergeQuietPrintsNothingAndStillMerges) {
  const std::string s1 = Simulate("s1.h5", "--episode-range 0:5");
  const std::string s2 = Simulate("s2.h5", "--episode-range 5:12");
  const std::string whole = Simulate("whole.h5");
  const CommandResult r =
      Endocp("merge --quiet '" + s1 + "' '" + s2 + "' --out '" + Path("merged.h5") + "'");
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_EQ(r.output, "");
  EXPECT_TRUE(endocp::test::ReadFile(Path("merged.h5")) == endocp::test::ReadFile(whole));
}

// The old summary printed radii without units, no line to paste into simulate, and for a
// set too small no K that would do (29 episodes for ε = 0.15, δ = 0.01).
TEST_F(Newcomer, CalibrateSaysTheUnitsHowToUseTheRadiiAndTheSmallestSetThatWorks) {
  const std::string data = Simulate("a.h5");  // 12 episodes
  const CommandResult small = Endocp("calibrate --in '" + data + "'");
  ASSERT_EQ(small.code, 0) << small.output;
  EXPECT_THAT(small.output, HasSubstr("every q is infinite; the smallest K with finite radii "
                                      "is 29"));
  EXPECT_THAT(small.output, Not(HasSubstr("as simulate options")));
  const CommandResult json = Endocp("calibrate --json --in '" + data + "'");
  EXPECT_THAT(json.output, HasSubstr("\"smallest_k\": 29"));
  // ε = 0.3, δ = 0.2: K ≥ ln 0.2 / ln 0.7 = 4.5, so 12 episodes give finite radii.
  const CommandResult ok = Endocp("calibrate --eps 0.3 --delta 0.2 --in '" + data + "'");
  ASSERT_EQ(ok.code, 0) << ok.output;
  EXPECT_THAT(ok.output, HasSubstr("q[agent 0] [m] ="));
  const size_t at = ok.output.find("as simulate options: ");
  ASSERT_NE(at, std::string::npos) << ok.output;
  const std::string options = ok.output.substr(at + 21, ok.output.find('\n', at) - at - 21);
  // The pasted radii are the calibrated ones, bit for bit (the shortest text that reads
  // back to each double), and simulate takes them.
  const CommandResult radii = Endocp("calibrate --eps 0.3 --delta 0.2 --json --in '" + data + "'");
  ASSERT_EQ(radii.code, 0) << radii.output;
  const nlohmann::json q = nlohmann::json::parse(radii.output)["q"];
  std::vector<double> pasted;
  for (size_t i = 0; i < options.size();) {
    const size_t eq = options.find('=', i);
    if (eq == std::string::npos) break;
    size_t p = eq + 1;
    while (p < options.size() && options[p] != ' ') {
      char* end = nullptr;
      pasted.push_back(std::strtod(options.c_str() + p, &end));
      p = static_cast<size_t>(end - options.c_str());
      if (p < options.size() && options[p] == ',') ++p;
    }
    i = p;
  }
  std::vector<double> want;
  for (const auto& row : q)
    for (const auto& v : row) want.push_back(v.get<double>());
  EXPECT_EQ(pasted, want) << options;
  const CommandResult sim = Endocp("simulate --episodes 1 --no-progress --quiet --out '" +
                                   Path("with_q.h5") + "' " + options);
  EXPECT_EQ(sim.code, 0) << sim.output << "\n" << options;
}

// The old header named neither the seed nor the radii.
TEST_F(Newcomer, TheSimulateHeaderShowsTheSeedAndTheRadii) {
  const CommandResult r = Endocp("simulate --episodes 2 --seed 7 --q 0.25 --threads 1 "
                                 "--no-progress --out '" + Path("s.h5") + "'");
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_THAT(r.output, HasSubstr("2 episodes, 2 agents, seed 7, q = 0.25 m, solver native"));
  EXPECT_THAT(r.output, HasSubstr(", 1 thread\n"));
  EXPECT_THAT(r.output, HasSubstr("(not_solved: rows without a solve, such as each episode's "
                                  "last row"));
}

}  // namespace
