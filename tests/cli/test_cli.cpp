// The endocp program as a user runs it: exit codes, messages, files left behind.
#include <fcntl.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <hdf5.h>

#include "tests/scratch.h"
#include "tests/test_sizes.h"

namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;
using endocp::test::CommandResult;
using endocp::test::Endocp;
using endocp::test::ReadFile;


class Cli : public endocp::test::ScratchDirTest {
 protected:
  std::string Write(const std::string& name, const std::string& text) const {
    std::ofstream(Path(name)) << text;
    return Path(name);
  }
  bool DirHasOnly(const std::vector<std::string>& names) const {
    size_t count = 0;
    for (const auto& e : fs::directory_iterator(dir_)) {
      ++count;
      if (std::find(names.begin(), names.end(), e.path().filename().string()) == names.end())
        return false;
    }
    return count == names.size();
  }
};

TEST_F(Cli, BadInputGetsOneClearMessageAndNonZeroExit) {
  const std::string out = " --out " + Path("x.h5");
  struct Case {
    std::string args, message;
  } cases[] = {
      {"simulate --agents 1" + out, "--agents"},
      {"simulate --agents 9" + out, "--agents"},
      {"simulate --episodes 0" + out, "--episodes"},
      {"simulate --episodes -4" + out, "--episodes"},
      {"simulate --bogus 3" + out, "--bogus"},
      {"simulate --solver cplex" + out, "--solver"},
      {"simulate --q 0.1 0.2" + out, "1 or H = 10"},
      {"simulate --q -0.5" + out, ">= 0"},
      {"simulate --q-agent 7=0.2" + out, "agent index"},
      {"simulate --q-agent 1=abc" + out, "not a number"},
      {"simulate --config " + Path("missing.toml") + out, "missing.toml"},
      {"simulate --out " + Path("no_such_dir/x.h5"), "no_such_dir"},
      {"", "a command is required: simulate, train"},
  };
  for (const Case& c : cases) {
    const CommandResult r = Endocp(c.args);
    EXPECT_EQ(r.code, 2) << c.args;
    EXPECT_THAT(r.output, HasSubstr(c.message)) << c.args;
  }
  EXPECT_TRUE(DirHasOnly({})) << "a failed run must leave no file behind";
}

TEST_F(Cli, ConfigFileUnknownKeysAreErrorsAndValuesApply) {
  const std::string bad = Write("bad.toml", "[simulate]\nagents = 3\nepisodez = 4\n");
  CommandResult r = Endocp("simulate --config " + bad + " --print-config");
  EXPECT_NE(r.code, 0);
  EXPECT_THAT(r.output, HasSubstr("episodez"));

  const std::string good = Write("good.toml", "[simulate]\nagents = 3\nq = [0.25]\n"
                                               "q-agent = [\"1=0.5\"]\nothers-use-q = true\n");
  r = Endocp("--config " + good + " simulate --print-config");
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_THAT(r.output, HasSubstr("agents = 3\n"));
  EXPECT_THAT(r.output, HasSubstr("q = [0.25]\n"));
  EXPECT_THAT(r.output, HasSubstr("others-use-q = true\n"));
  // The command line overrides the file, and --config also works after the subcommand.
  r = Endocp("simulate --config " + good + " --agents 4 --print-config");
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_THAT(r.output, HasSubstr("agents = 4\n"));
}

TEST_F(Cli, PrintedConfigReadsBackToTheSameConfig) {
  for (const char* args : {"simulate --print-config", "simulate --agents 3 --print-config"}) {
    const CommandResult a = Endocp(args);
    ASSERT_EQ(a.code, 0) << a.output;
    const CommandResult b = Endocp("simulate --config " + Write("defaults.toml", a.output) +
                                   " --print-config");
    ASSERT_EQ(b.code, 0) << b.output;
    EXPECT_EQ(a.output, b.output);
  }
  for (const char* name : {"simulate-2agent.toml", "simulate-3agent.toml"}) {
    const CommandResult r = Endocp(std::string("simulate --config ") + ENDOCP_SOURCE_DIR +
                                   "/configs/" + name + " --print-config");
    EXPECT_EQ(r.code, 0) << name << ": " << r.output;
  }
  const CommandResult first = Endocp("simulate --agents 3 --episodes 7 --q 0.1 --q-agent 2=0.3 "
                           "--seed 99 --max-time 12.5 --print-config");
  ASSERT_EQ(first.code, 0) << first.output;
  const std::string file = Write("effective.toml", first.output);
  const CommandResult second = Endocp("simulate --config " + file + " --print-config");
  ASSERT_EQ(second.code, 0) << second.output;
  EXPECT_EQ(first.output, second.output);
}

TEST_F(Cli, HelpTeaches) {
  const CommandResult r = Endocp("simulate --help");
  EXPECT_EQ(r.code, 0);
  for (const char* s : {"--agents", "--episodes", "--threads", "--q ", "--q-agent", "--config",
                        "--print-config", "Example"})
    EXPECT_THAT(r.output, HasSubstr(s));
}

// The whole file, every dataset and attribute, at 1, 2 and 3 threads, for 2 and 3 agents
// (every agent using q in the 3-agent case), over several checkpoint units and with
// injected faults so the failure counts and statuses vary between episodes.
TEST_F(Cli, ThreadCountDoesNotChangeTheOutputFile) {
  // Sanitizer builds: 3 units of 20 rather than 4 of 50 (tests/test_sizes.h).
  const int episodes = endocp::test::Sized(160, 60), unit = endocp::test::Sized(50, 20);
  for (const std::string setup : {"--agents 2 --q 0.1", "--agents 3 --others-use-q --q 0.1"}) {
    const std::string common = "simulate " + setup + " --episodes " + std::to_string(episodes) +
                               " --seed 5 --checkpoint-episodes " + std::to_string(unit) +
                               " --fault-solve-fail 0.02 --fault-predictor-nan 0.02 "
                               "--no-progress --out ";
    std::string first;
    for (int threads : {1, 2, 3}) {
      const std::string name = "t" + std::to_string(threads) + ".h5";
      const CommandResult r = Endocp(common + Path(name) + " --threads " + std::to_string(threads));
      ASSERT_EQ(r.code, 0) << r.output;
      EXPECT_THAT(r.output, HasSubstr("collision"));
      EXPECT_THAT(r.output, HasSubstr("episodes/s"));
      const std::string bytes = ReadFile(Path(name));
      ASSERT_GT(bytes.size(), endocp::test::Sized(100000u, 30000u));
      if (threads == 1) {
        first = bytes;
      } else {
        EXPECT_TRUE(bytes == first) << setup << ": the file differs between --threads 1 and "
                                    << threads;
      }
    }
    EXPECT_TRUE(DirHasOnly({"t1.h5", "t2.h5", "t3.h5"}));
    for (const char* name : {"t1.h5", "t2.h5", "t3.h5"}) fs::remove(Path(name));
  }
}

// The numbers of a JSON value that follows `key` (arrays flattened; null as NaN), up to
// the next key or the end of the document.
std::vector<double> NumbersAfter(const std::string& json, const std::string& key) {
  std::vector<double> out;
  size_t i = json.find("\"" + key + "\":");
  if (i == std::string::npos) return out;
  i += key.size() + 3;
  while (i < json.size() && json[i] != '"' && json[i] != '}') {
    if (json.compare(i, 4, "null") == 0) {
      out.push_back(std::nan(""));
      i += 4;
    } else if (json[i] == '-' || (json[i] >= '0' && json[i] <= '9')) {
      char* end = nullptr;
      out.push_back(std::strtod(json.c_str() + i, &end));
      i = static_cast<size_t>(end - json.c_str());
    } else {
      ++i;
    }
  }
  return out;
}

// calibrate --json against tests/cli/calibrate_reference.py: h5py, explicit loops over
// the raw datasets and a brute-force binomial rank, sharing no code with endocp.
TEST_F(Cli, CalibrateJsonEqualsAnIndependentReference) {
  if (std::system("/usr/bin/python3 -c 'import h5py, numpy' >/dev/null 2>&1") != 0)
    GTEST_SKIP() << "/usr/bin/python3 lacks h5py or numpy";
  const CommandResult sim = Endocp("simulate --episodes 120 --seed 4 --no-progress --out " +
                                   Path("cal.h5"));
  ASSERT_EQ(sim.code, 0) << sim.output;
  for (const char* mode : {"per-agent", "joint"}) {
    const std::string args = std::string(" 0.2 0.1 ") + mode;
    const CommandResult ours = Endocp("calibrate --in " + Path("cal.h5") +
                                      " --eps 0.2 --delta 0.1 --json --score " + mode);
    ASSERT_EQ(ours.code, 0) << ours.output;
    const CommandResult ref = endocp::test::Run(
        std::string("/usr/bin/python3 ") + ENDOCP_SOURCE_DIR + "/tests/cli/calibrate_reference.py " +
        Path("cal.h5") + args);
    ASSERT_EQ(ref.code, 0) << ref.output;
    EXPECT_EQ(NumbersAfter(ours.output, "K"), NumbersAfter(ref.output, "K"));
    EXPECT_EQ(NumbersAfter(ours.output, "p"), NumbersAfter(ref.output, "p"));
    const std::vector<double> q = NumbersAfter(ours.output, "q");
    const std::vector<double> want = NumbersAfter(ref.output, "q");
    ASSERT_EQ(q.size(), 20u) << ours.output;
    ASSERT_EQ(want.size(), q.size()) << ref.output;
    for (size_t i = 0; i < q.size(); ++i)
      EXPECT_NEAR(q[i], want[i], 1e-12 * std::max(1.0, want[i])) << mode << " radius " << i;
  }
}

TEST_F(Cli, CalibratePrintsRadiiAsJson) {
  const CommandResult sim = Endocp("simulate --episodes 40 --seed 3 --no-progress --out " +
                                   Path("cal.h5"));
  ASSERT_EQ(sim.code, 0) << sim.output;
  const CommandResult r = Endocp("calibrate --in " + Path("cal.h5") + " --eps 0.2 --delta 0.1 --json");
  ASSERT_EQ(r.code, 0) << r.output;
  for (const char* key : {"\"K\": 40", "\"v\": ", "\"p\": ", "\"eps_effective\": ", "\"q\": ["})
    EXPECT_THAT(r.output, HasSubstr(key));
  const CommandResult tiny = Endocp("calibrate --in " + Path("cal.h5") + " --eps 0.01 --json");
  ASSERT_EQ(tiny.code, 0) << tiny.output;
  EXPECT_THAT(tiny.output, HasSubstr("\"too_small\": true"));
  EXPECT_THAT(tiny.output, HasSubstr("null"));
  EXPECT_NE(Endocp("calibrate --in " + Path("nothing.h5")).code, 0);
  EXPECT_NE(Endocp("calibrate --in " + Path("cal.h5") + " --score mean").code, 0);
}

}  // namespace

// ------------------------------------------------------------------ reproduce

// Tiny budgets: every method, two iterations each, a few seconds.
const char kTinyProtocol[] =
    "reproduce --tune-episodes 16 --cal-episodes 20 --iteration-cal 16 --iteration-tune 8 "
    "--test-episodes 8 --train-epochs 1 --train-hidden 6 --train-layers 1 --eps 0.3 "
    "--delta 0.2 --max-iterations 2 --no-progress";

// One metric of every row of /methods/<method>/metrics/<name> in a run file.
std::vector<double> ReadMetric(const std::string& file, const std::string& method,
                               const std::string& name) {
  std::vector<double> out;
  const hid_t f = H5Fopen(file.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  if (f < 0) return out;
  const std::string path = "/methods/" + method + "/metrics/" + name;
  const hid_t d = H5Dopen2(f, path.c_str(), H5P_DEFAULT);
  if (d >= 0) {
    const hid_t space = H5Dget_space(d);
    out.resize(static_cast<size_t>(H5Sget_simple_extent_npoints(space)));
    if (H5Dread(d, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, out.data()) < 0) out.clear();
    H5Sclose(space);
    H5Dclose(d);
  }
  H5Fclose(f);
  return out;
}

// The comparison table's own numbers (the left of each "ours | paper" pair) against the
// run file: every method's row holds that method's metrics at the row the label names; the
// row of ACI, beyond the paper, is labelled "ACI†", has "-" for every paper cell and the
// footnote under it.
void ExpectComparisonTableMatchesRunFile(const std::string& output, const std::string& run) {
  const size_t table = output.find("Performance metrics comparison for");
  ASSERT_NE(table, std::string::npos) << output;
  std::istringstream lines(output.substr(table));
  std::string line;
  std::getline(lines, line);  // title
  std::getline(lines, line);  // column heads
  const char* metrics[] = {"collision", "ego_deviation", "other_deviation",
                           "misdetection", "nav_time", "success"};
  const std::string dagger = "\u2020";
  int rows = 0;
  while (std::getline(lines, line) && !line.empty()) {
    if (line.rfind("  " + dagger + " not in the paper", 0) == 0) break;  // the footnote
    std::istringstream in(line);
    std::string label, method;
    in >> label;
    const bool beyond = label.size() > dagger.size() &&
                        label.compare(label.size() - dagger.size(), dagger.size(), dagger) == 0;
    if (beyond) label.resize(label.size() - dagger.size());
    for (char c : label) method += static_cast<char>(std::tolower(c));
    EXPECT_EQ(beyond, method == "aci") << line;
    size_t row = method == "ncp" ? 0 : ReadMetric(run, method, "collision").size() - 1;
    if (method == "icp" || method == "iscp") {
      std::string r;
      in >> r;  // "r=R"
      row = std::stoul(r.substr(2));
    }
    for (const char* m : metrics) {
      std::string ours, bar, paper;
      in >> ours >> bar >> paper;
      ASSERT_EQ(bar, "|") << line;
      if (beyond) {
        EXPECT_EQ(paper, "-") << line;
      }
      const std::vector<double> values = ReadMetric(run, method, m);
      ASSERT_LT(row, values.size()) << method << " " << m;
      const double v = values[row];
      if (ours == "-") {
        EXPECT_TRUE(std::isnan(v)) << line << ": " << m << " = " << v;
      } else {
        EXPECT_NEAR(std::stod(ours), v, 0.005 + 1e-9) << line << ": " << m;
      }
    }
    ++rows;
  }
  EXPECT_EQ(rows, 5) << "NCP, BCP, ICP, ISCP and ACI rows";
  EXPECT_EQ(line.rfind("  " + dagger + " not in the paper", 0), 0u) << "the footnote: " << line;
}

bool PythonHasReportModules();

// reproduce --seeds against tests/cli/seed_study_check.py (h5py, numpy and a t table derived
// by hand): every interval of /summary recomputed from the per-seed metrics, and each seed's
// group equal, dataset by dataset and byte for byte, to the single-seed run of that seed.
TEST_F(Cli, SeedStudyIntervalsAndPerSeedGroupsMatchIndependentReferences) {
  if (std::system("/usr/bin/python3 -c 'import h5py, numpy' >/dev/null 2>&1") != 0)
    GTEST_SKIP() << "/usr/bin/python3 lacks h5py or numpy";
  const std::string multi = Path("seeds.h5");
  const CommandResult r = Endocp(std::string(kTinyProtocol) + " --no-report --seeds 1,3-4 --out " +
                                 multi);
  ASSERT_EQ(r.code, 0) << r.output;
  for (const char* s : {"Over 3 seeds: mean ± half-width of the 95 % Student-t interval",
                        "Performance metrics comparison for 2 agents", "ours | paper",
                        "ICP: stopping iteration per seed:", "seed 4 (3 of 3)"})
    EXPECT_THAT(r.output, HasSubstr(s));
  const std::string check =
      std::string("/usr/bin/python3 ") + ENDOCP_SOURCE_DIR + "/tests/cli/seed_study_check.py ";
  const CommandResult intervals = endocp::test::Run(check + "intervals " + multi);
  EXPECT_EQ(intervals.code, 0) << intervals.output;
  // The report tool draws the multi-seed figures (Python and matplotlib: Release only, as
  // the sanitizers instrument none of it).
  if (!endocp::test::kSanitized && PythonHasReportModules()) {
    const CommandResult fig = endocp::test::Run(std::string("/usr/bin/python3 ") +
                                                ENDOCP_SOURCE_DIR + "/tools/report/endocp_report.py " +
                                                multi + " --quiet --out " + Path("seedfig"));
    EXPECT_EQ(fig.code, 0) << fig.output;
    for (const char* png : {"seeds_headline.png", "seeds_stop_iteration.png"})
      EXPECT_GT(std::filesystem::file_size(Path("seedfig/") + png), 1000u) << png;
  }
  // Each seed's group against its own run: both in Release, the last one in sanitizer builds.
  const std::vector<std::string> singles =
      endocp::test::kSanitized ? std::vector<std::string>{"4"} : std::vector<std::string>{"3", "4"};
  for (const std::string& seed : singles) {
    const std::string single = Path("seed" + seed + ".h5");
    const CommandResult one = Endocp(std::string(kTinyProtocol) + " --no-report --seed " + seed +
                                     " --out " + single);
    ASSERT_EQ(one.code, 0) << one.output;
    const CommandResult same = endocp::test::Run(check + "same " + multi + " " + seed + " " + single);
    EXPECT_EQ(same.code, 0) << "seed " << seed << ":\n" << same.output;
  }
}

TEST_F(Cli, BadSeedListsAreRefused) {
  const std::string base = std::string(kTinyProtocol) + " --no-report --out " + Path("bad.h5");
  const std::pair<const char*, const char*> cases[] = {
      {"--seeds 3-1", "the range '3-1' ends below its start"},
      {"--seeds 1,,2", "has an empty item"},
      {"--seeds 1,x", "'x' is not a seed"},
      {"--seeds 1-3,2", "seed 2 is given twice"},
      {"--seeds 1-5000", "more than 1000 seeds"},
      {"--seeds -2", "'-2' is not a seed"},
      {"--seed 1 --seeds 2", "give either --seed (one run) or --seeds"}};
  for (const auto& [args, message] : cases) {
    const CommandResult r = Endocp(base + " " + args);
    EXPECT_EQ(r.code, 2) << args << ":\n" << r.output;
    EXPECT_THAT(r.output, HasSubstr(message)) << args;
    if (std::string(args).rfind("--seeds", 0) == 0) {
      EXPECT_THAT(r.output, HasSubstr("--seeds")) << args;
    }
  }
  EXPECT_FALSE(std::filesystem::exists(Path("bad.h5")));
  EXPECT_FALSE(std::filesystem::exists(Path("bad.h5.parts")));
  // A config file's seed (configs/paper-3agent.toml has one) is overridden, not refused.
  const CommandResult ok = Endocp("reproduce --config " + std::string(ENDOCP_SOURCE_DIR) +
                                  "/configs/paper-3agent.toml --seeds 4-5 --print-config");
  EXPECT_EQ(ok.code, 0) << ok.output;
  EXPECT_THAT(ok.output, HasSubstr("seeds = [\"4-5\"]"));
}

bool PythonHasReportModules() {
  return std::system("/usr/bin/python3 -c 'import h5py, matplotlib, numpy' >/dev/null 2>&1") == 0;
}

TEST_F(Cli, ReproducePrintsThePapersTablesAndWritesTheRunFileAndFigures) {
  const std::string out = Path("run.h5");
  const CommandResult r =
      Endocp(std::string(kTinyProtocol) + " --out " + out + " --report-dir " + Path("fig") +
             " --python /usr/bin/python3");  // the interpreter PythonHasReportModules asks
  ASSERT_EQ(r.code, 0) << r.output;
  for (const char* s :
       {"Performance metrics comparison for 2 agents", "ours | paper",
        "Performance metrics over iterations of the ICP framework",
        "Performance metrics over iterations of the ISCP framework",
        "Misdetection rate (%) of ICP", "Misdetection rate (%) of ISCP", "Convergence",
        "predictor bcp", "predictor iscp_2", "run file"}) {
    EXPECT_THAT(r.output, HasSubstr(s));
  }
  ExpectComparisonTableMatchesRunFile(r.output, out);
  if (PythonHasReportModules()) {
    for (const char* png : {"q_icp.png", "q_iscp.png", "convergence.png", "metrics_icp.png",
                            "misdetection_steps_iscp.png", "trajectories_ep0.png"}) {
      EXPECT_TRUE(fs::exists(Path("fig") + "/" + png)) << png << "\n" << r.output;
    }
  } else {
    EXPECT_THAT(r.output, HasSubstr("figures: skipped"));
  }
}

TEST_F(Cli, ReproduceBadInputExitsTwoAndLeavesNothing) {
  for (const std::string args : {"--eps 1.5", "--methods ncp foo", "--gamma-icp 0",
                                 "--test-episodes 0", "--train-hidden 0"}) {
    const CommandResult r = Endocp("reproduce " + args + " --out " + Path("x.h5"));
    EXPECT_EQ(r.code, 2) << args << ": " << r.output;
  }
  // The gamma study's keys: the error names the option.
  for (const std::string args : {"--gamma-study 0.2 0", "--gamma-study 0.8 0.8",
                                 "--min-iterations 101"}) {
    const CommandResult r = Endocp("reproduce " + args + " --out " + Path("x.h5"));
    EXPECT_EQ(r.code, 2) << args << ": " << r.output;
    EXPECT_THAT(r.output, HasSubstr(args.substr(0, args.find(' ')))) << args;
  }
  const std::string bad = Write("bad.toml", "[reproduce]\nagents = 3\ngama-icp = 0.5\n");
  const CommandResult r = Endocp("reproduce --config " + bad + " --out " + Path("x.h5"));
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.output, HasSubstr("gama-icp"));
  EXPECT_TRUE(DirHasOnly({"bad.toml"}));
}

TEST_F(Cli, ReproduceConfigsAreTheDefaultsAndReadBack) {
  const CommandResult defaults = Endocp("reproduce --print-config");
  ASSERT_EQ(defaults.code, 0) << defaults.output;
  const CommandResult two = Endocp(std::string("reproduce --config ") + ENDOCP_SOURCE_DIR +
                                   "/configs/paper-2agent.toml --print-config");
  ASSERT_EQ(two.code, 0) << two.output;
  // The shipped 2-agent config changes nothing but the output name and spells out the
  // diameter (the default 0 means 10 m for two agents).
  auto without = [](std::string s) {
    for (const char* key : {"\nout = ", "\ndiameter = "}) {
      const size_t a = s.find(key);
      if (a != std::string::npos) s.erase(a, s.find('\n', a + 1) - a);
    }
    return s;
  };
  EXPECT_THAT(two.output, HasSubstr("\ndiameter = 10.0\n"));
  EXPECT_EQ(without(defaults.output), without(two.output));
  const CommandResult three = Endocp(std::string("reproduce --config ") + ENDOCP_SOURCE_DIR +
                                     "/configs/paper-3agent.toml --print-config");
  ASSERT_EQ(three.code, 0) << three.output;
  for (const char* s : {"agents = 3\n", "others-use-q = true\n", "eps = 0.1\n", "phi = 0.2\n",
                        "gamma-icp = 0.9\n", "diameter = 15.0\n"}) {
    EXPECT_THAT(three.output, HasSubstr(s));
  }
  const CommandResult back =
      Endocp("reproduce --config " + Write("three.toml", three.output) + " --print-config");
  EXPECT_EQ(back.output, three.output);
}

TEST_F(Cli, ReportToolDrawsASyntheticRunAndRejectsOtherFiles) {
  if (!PythonHasReportModules()) GTEST_SKIP() << "/usr/bin/python3 lacks h5py or matplotlib";
  const std::string tools = std::string(ENDOCP_SOURCE_DIR) + "/tools/report/";
  auto run = [](const std::string& cmd) {
    const int status = std::system((cmd + " >/dev/null 2>&1").c_str());
    return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  };
  ASSERT_EQ(run("/usr/bin/python3 " + tools + "make_synthetic_run.py " + Path("syn.h5")), 0);
  ASSERT_EQ(run("/usr/bin/python3 " + tools + "endocp_report.py " + Path("syn.h5") + " --out " +
                Path("syn") + " --quiet"),
            0);
  EXPECT_TRUE(fs::exists(Path("syn") + "/convergence.png"));
  // A simulate file is not a run file; a missing file neither.
  ASSERT_EQ(Endocp("simulate --episodes 2 --max-time 3 --no-progress --out " + Path("sim.h5")).code, 0);
  EXPECT_EQ(run("/usr/bin/python3 " + tools + "endocp_report.py " + Path("sim.h5")), 2);
  EXPECT_EQ(run("/usr/bin/python3 " + tools + "endocp_report.py " + Path("none.h5")), 2);
}
