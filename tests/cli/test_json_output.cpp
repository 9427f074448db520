// --json and --quiet as a script uses them: stdout parsed whole by nlohmann-json (one
// document, nothing else), its values checked against the files the command wrote and
// against independent computations, stderr kept apart; --quiet prints nothing.
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <numeric>
#include <string>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <hdf5.h>
#include <nlohmann/json.hpp>

#include "tests/scratch.h"

namespace {

using ::testing::HasSubstr;
using endocp::test::ReadFile;
using nlohmann::json;

struct SplitResult {
  int code = -1;
  std::string out;  // stdout alone
  std::string err;  // stderr alone
};

class JsonOutput : public endocp::test::ScratchDirTest {
 protected:
  // Runs `endocp <args>`.
  SplitResult Run(const std::string& args) const {
    return RunCommand(std::string(ENDOCP_BINARY) + " " + args);
  }
  // Runs `command` through the shell with stdout and stderr apart: the group sends its
  // stderr to a file, so the helper's own 2>&1 finds nothing left to merge.
  SplitResult RunCommand(const std::string& command) const {
    const std::string err = Path("stderr.txt");
    const endocp::test::CommandResult r = endocp::test::Run("{ " + command + " 2>'" + err + "'; }");
    return {r.code, r.output, ReadFile(err)};
  }
  // The whole of stdout as one JSON document (parse fails on anything before or after it).
  static json Document(const SplitResult& r) {
    json doc;
    try {
      doc = json::parse(r.out);
    } catch (const json::exception& e) {
      ADD_FAILURE() << "stdout is not one JSON document: " << e.what() << "\n" << r.out;
    }
    return doc;
  }
  // A small simulate file; returns its path.
  std::string Simulate(const std::string& name, int episodes, int seed) const {
    const std::string path = Path(name);
    const SplitResult r = Run("simulate --episodes " + std::to_string(episodes) + " --seed " +
                              std::to_string(seed) + " --quiet --out " + path);
    EXPECT_EQ(r.code, 0) << r.err;
    return path;
  }
};

// A whole dataset of `file` read as `type`; empty if it cannot be read.
template <class T>
std::vector<T> ReadDataset(const std::string& file, const std::string& name, hid_t type) {
  std::vector<T> out;
  const hid_t f = H5Fopen(file.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  if (f < 0) return out;
  const hid_t d = H5Dopen2(f, name.c_str(), H5P_DEFAULT);
  if (d >= 0) {
    const hid_t space = H5Dget_space(d);
    out.resize(static_cast<size_t>(H5Sget_simple_extent_npoints(space)));
    if (H5Dread(d, type, H5S_ALL, H5S_ALL, H5P_DEFAULT, out.data()) < 0) out.clear();
    H5Sclose(space);
    H5Dclose(d);
  }
  H5Fclose(f);
  return out;
}

void ExpectKeys(const json& doc, const std::vector<std::string>& keys) {
  ASSERT_TRUE(doc.is_object()) << doc;
  for (const std::string& k : keys) EXPECT_TRUE(doc.contains(k)) << "missing key '" << k << "'";
}

TEST_F(JsonOutput, SimulateDocumentAgreesWithTheFileItWrote) {
  const std::string file = Path("run.h5");
  const SplitResult r = Run("simulate --agents 3 --episodes 30 --seed 6 --q 0.2 --threads 2 "
                            "--fault-solve-fail 0.02 --json --out " + file);
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_THAT(r.err, HasSubstr("[progress] episodes 30/30")) << "progress goes to stderr";
  const json doc = Document(r);
  ASSERT_NO_FATAL_FAILURE(ExpectKeys(
      doc, {"output", "episodes", "episodes_simulated", "agents", "solver", "predictor",
            "threads", "collisions", "collision_rate", "agent_episodes", "agent_collisions",
            "agent_collision_rate", "successes", "success_rate", "mean_ego_nav_time_s",
            "mean_ego_deviation_m", "mean_other_deviation_m", "solves", "solver_failures",
            "predictions", "predictor_failures", "solve_status", "episode_status",
            "wall_time_s", "episodes_per_s", "solves_per_s", "mean_solve_ms"}));
  EXPECT_EQ(doc["output"], file);
  EXPECT_EQ(doc["solver"], "native");
  EXPECT_EQ(doc["predictor"], "cv");
  EXPECT_EQ(doc["agents"], 3);
  EXPECT_EQ(doc["threads"], 2);
  for (const char* k : {"episodes", "collisions", "solves", "solver_failures", "successes"})
    EXPECT_TRUE(doc[k].is_number_integer()) << k;

  // Against the file: E from the offsets, collisions and successes from the per-episode
  // datasets.
  const std::vector<int64_t> offsets = ReadDataset<int64_t>(file, "/episode_offset", H5T_NATIVE_INT64);
  const std::vector<int8_t> success = ReadDataset<int8_t>(file, "/success", H5T_NATIVE_INT8);
  const std::vector<int8_t> collided = ReadDataset<int8_t>(file, "/collided", H5T_NATIVE_INT8);
  ASSERT_EQ(offsets.size(), 31u);
  ASSERT_EQ(collided.size(), 90u);
  EXPECT_EQ(doc["episodes"], 30);
  EXPECT_EQ(doc["episodes_simulated"], 30);
  int64_t episodes_with_collision = 0, agent_collisions = 0;
  for (int e = 0; e < 30; ++e) {
    int any = 0;
    for (int j = 0; j < 3; ++j) any += collided[e * 3 + j];
    agent_collisions += any;
    episodes_with_collision += any > 0;
  }
  EXPECT_EQ(doc["collisions"], episodes_with_collision);
  EXPECT_EQ(doc["agent_collisions"], agent_collisions);
  EXPECT_EQ(doc["agent_episodes"], 90);
  EXPECT_EQ(doc["successes"], std::accumulate(success.begin(), success.end(), 0));
  EXPECT_DOUBLE_EQ(doc["collision_rate"].get<double>(), episodes_with_collision / 30.0);
  EXPECT_DOUBLE_EQ(doc["success_rate"].get<double>(), doc["successes"].get<double>() / 30.0);

  // The status tables count every (row, agent) of the file and every episode once.
  int64_t decisions = 0, ends = 0;
  for (const auto& [name, count] : doc["solve_status"].items()) decisions += count.get<int64_t>();
  for (const auto& [name, count] : doc["episode_status"].items()) ends += count.get<int64_t>();
  EXPECT_EQ(decisions, offsets.back() * 3);
  EXPECT_EQ(doc["solve_status"]["not_solved"].get<int64_t>() + doc["solves"].get<int64_t>(),
            decisions) << "every row but an episode's last has a solve per agent";
  EXPECT_EQ(ends, 30);
  EXPECT_GT(doc["solver_failures"].get<int64_t>(), 0) << "--fault-solve-fail 0.02";
  EXPECT_NEAR(doc["episodes_per_s"].get<double>(), 30 / doc["wall_time_s"].get<double>(), 1e-6);
}

// A path that is not UTF-8 cannot be a JSON string: its bad bytes become U+FFFD, and the
// document still parses.
TEST_F(JsonOutput, ANonUtf8PathStillGivesAValidDocument) {
  const endocp::test::NonUtf8TempDir dir("json");
  const SplitResult r =
      Run("simulate --episodes 2 --max-time 3 --json --quiet --out '" + dir.File("x.h5") + "'");
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(r.err, "");
  const json doc = Document(r);
  EXPECT_THAT(doc["output"].get<std::string>(), HasSubstr("_\xEF\xBF\xBD\xEF\xBF\xBD_"));
}

// calibrate's radii against tests/cli/calibrate_reference.py (h5py and a brute-force
// binomial rank, no endocp code), both parsed as JSON.
TEST_F(JsonOutput, CalibrateDocumentEqualsTheBruteForceOrderStatistic) {
  if (std::system("/usr/bin/python3 -c 'import h5py, numpy' >/dev/null 2>&1") != 0)
    GTEST_SKIP() << "/usr/bin/python3 lacks h5py or numpy";
  const std::string file = Simulate("cal.h5", 60, 8);
  const SplitResult r = Run("calibrate --in " + file + " --eps 0.25 --delta 0.1 --json");
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(r.err, "");
  const json doc = Document(r);
  ASSERT_NO_FATAL_FAILURE(ExpectKeys(doc, {"K", "v", "p", "eps_effective", "too_small", "q",
                                           "in", "group", "agents", "horizon", "eps", "delta",
                                           "score"}));
  const SplitResult ref = RunCommand(std::string("/usr/bin/python3 ") + ENDOCP_SOURCE_DIR +
                              "/tests/cli/calibrate_reference.py " + file + " 0.25 0.1 per-agent");
  ASSERT_EQ(ref.code, 0) << ref.err;
  const json want = json::parse(ref.out);
  EXPECT_EQ(doc["K"], 60);
  EXPECT_EQ(doc["K"], want["K"]);
  EXPECT_EQ(doc["p"], want["p"]);
  EXPECT_EQ(doc["p"].get<int64_t>(), 60 + 1 - doc["v"].get<int64_t>());
  EXPECT_EQ(doc["too_small"], false);
  EXPECT_EQ(doc["agents"], 2);
  EXPECT_EQ(doc["horizon"], 10);
  ASSERT_EQ(doc["q"].size(), 2u);
  for (size_t j = 0; j < 2; ++j) {
    ASSERT_EQ(doc["q"][j].size(), 10u);
    for (size_t k = 0; k < 10; ++k) {
      const double w = want["q"][j][k].get<double>();
      EXPECT_NEAR(doc["q"][j][k].get<double>(), w, 1e-12 * std::max(1.0, w)) << j << "," << k;
    }
  }
  // Too few episodes for (eps, delta): every radius is infinite, written null.
  const json tiny = Document(Run("calibrate --in " + file + " --eps 0.01 --delta 0.01 --json"));
  EXPECT_EQ(tiny["too_small"], true);
  EXPECT_TRUE(tiny["q"][1][9].is_null());
}

TEST_F(JsonOutput, BenchDocumentHoldsEveryMeasurementAndItsRatios) {
  const SplitResult r = Run("bench --solvers native ipopt --episodes 4 --ipopt-episodes 1 "
                            "--threads 1 2 --json");
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_THAT(r.err, HasSubstr("bench: native at 2 thread(s)"));
  const json doc = Document(r);
  ASSERT_NO_FATAL_FAILURE(ExpectKeys(doc, {"agents", "seed", "write", "repeat", "measurements",
                                           "throughput_ratios"}));
  ASSERT_EQ(doc["measurements"].size(), 4u);
  const std::vector<std::pair<std::string, int>> order = {
      {"native", 1}, {"native", 2}, {"ipopt", 1}, {"ipopt", 2}};
  double native1 = 0, ipopt1 = 0;
  for (size_t i = 0; i < 4; ++i) {
    const json& m = doc["measurements"][i];
    EXPECT_EQ(m["solver"], order[i].first);
    EXPECT_TRUE(m["threads"].is_number_integer());
    EXPECT_EQ(m["threads"], order[i].second);
    EXPECT_EQ(m["episodes"], order[i].first == "native" ? 4 : 1);
    const double eps = m["episodes_per_s"].get<double>();
    EXPECT_NEAR(eps, m["episodes"].get<double>() / m["wall_time_s"].get<double>(), 1e-9 * eps);
    if (order[i].second == 1) {
      EXPECT_EQ(m["speedup_vs_1_thread"], 1.0);
      (order[i].first == "native" ? native1 : ipopt1) = eps;
    }
  }
  ASSERT_EQ(doc["throughput_ratios"].size(), 2u);
  const json& ratio = doc["throughput_ratios"][0];
  EXPECT_EQ(ratio["solver"], "native");
  EXPECT_EQ(ratio["reference"], "ipopt");
  EXPECT_EQ(ratio["threads"], 1);
  EXPECT_NEAR(ratio["ratio"].get<double>(), native1 / ipopt1, 1e-9 * native1 / ipopt1);
}

// A fraction of a thread is refused, from the command line and from a config file, never
// truncated; 0 is below the range.
TEST_F(JsonOutput, BenchThreadsAreWholeNumbers) {
  SplitResult r = Run("bench --solvers native --episodes 1 --threads 1 1.5");
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, HasSubstr("--threads: expected an integer, got 1.5"));
  EXPECT_EQ(r.out, "");
  std::ofstream(Path("b.toml")) << "[bench]\nthreads = [2, 0.5]\n";
  r = Run("bench --config " + Path("b.toml"));
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, HasSubstr("line 2: [bench] threads = [2, 0.5]: expected an integer, got 0.5"));
  r = Run("bench --threads 0");
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, HasSubstr("--threads"));
  std::ofstream(Path("b.toml")) << "[bench]\nthreads = [3, 1]\n";
  r = Run("bench --config " + Path("b.toml") + " --print-config");
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_THAT(r.out, HasSubstr("\nthreads = [3, 1]\n"));
}

TEST_F(JsonOutput, TrainDocumentHoldsEveryEpochAndTheTables) {
  const std::string data = Simulate("data.h5", 24, 2);
  const SplitResult r = Run("train --data " + data + " --episodes 0:18 --test-episodes 18: "
                            "--epochs 3 --hidden 4 --layers 1 --val-fraction 0.25 --json --out " +
                            Path("model.h5"));
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_THAT(r.err, HasSubstr("epoch   1/3")) << "the epoch lines go to stderr";
  const json doc = Document(r);
  ASSERT_NO_FATAL_FAILURE(ExpectKeys(
      doc, {"data", "groups", "episodes", "dt_s", "layers", "hidden", "neighbours", "horizon",
            "model", "epochs", "stopped_early", "best_epoch", "best_validation_loss_m2",
            "seconds", "validation_episodes", "validation", "test"}));
  EXPECT_EQ(doc["episodes"], 18);
  EXPECT_EQ(doc["hidden"], 4);
  EXPECT_EQ(doc["model"], Path("model.h5"));
  EXPECT_FALSE(ReadFile(Path("model.h5")).empty());
  // The best epoch is the one of least validation loss, and is marked improved.
  const json& epochs = doc["epochs"];
  ASSERT_GE(epochs.size(), 1u);
  ASSERT_LE(epochs.size(), 3u);
  size_t best = 0;
  for (size_t i = 0; i < epochs.size(); ++i) {
    EXPECT_EQ(epochs[i]["epoch"], i + 1);
    if (epochs[i]["validation_loss_m2"] < epochs[best]["validation_loss_m2"]) best = i;
  }
  EXPECT_EQ(doc["best_epoch"], best + 1);
  EXPECT_EQ(doc["best_validation_loss_m2"], epochs[best]["validation_loss_m2"]);
  EXPECT_EQ(epochs[best]["improved"], true);
  for (const char* table : {"validation", "test"}) {
    const json& t = doc[table];
    ASSERT_TRUE(t.is_object()) << table;
    ASSERT_EQ(t["predictors"].size(), 3u);
    EXPECT_EQ(t["predictors"][0]["name"], "cv");
    EXPECT_EQ(t["predictors"][2]["name"], "lstm");
    EXPECT_GT(t["predictors"][2]["windows"].get<int64_t>(), 0);
  }
  EXPECT_EQ(doc["test"]["range"], "18:");
  EXPECT_EQ(doc["test"]["episodes"], 6);
  EXPECT_EQ(doc["validation"]["episodes"], doc["validation_episodes"]);
}

const char kTinyProtocol[] =
    "reproduce --tune-episodes 16 --cal-episodes 20 --iteration-cal 16 --iteration-tune 8 "
    "--test-episodes 8 --train-epochs 1 --train-hidden 6 --train-layers 1 --eps 0.3 "
    "--delta 0.2 --max-iterations 2";

// --seeds --json: every comparison interval of "aggregate" recomputed here from the per-seed
// documents, with t_{0.975,2} = a sqrt(2 / (1 - a^2)), a = 0.95, from the closed-form CDF of
// Student's t with 2 degrees of freedom; and nothing but the document on stdout.
TEST_F(JsonOutput, SeedStudyDocumentsIntervalsRecomputeFromThePerSeedDocuments) {
  const SplitResult r = Run(std::string(kTinyProtocol) + " --seeds 5-7 --no-report --json --out " +
                            Path("seeds.h5"));
  ASSERT_EQ(r.code, 0) << r.err;
  const json doc = Document(r);
  EXPECT_EQ(doc["seeds"], json::parse("[5, 6, 7]"));
  ASSERT_EQ(doc["per_seed"].size(), 3u);
  const double t2 = 0.95 * std::sqrt(2 / (0.05 * 1.95));  // 1 - a^2 = (1 - a)(1 + a)
  ASSERT_NEAR(t2, 4.302652729911275, 1e-9);
  int checked = 0;
  for (const json& m : doc["aggregate"]["methods"]) {
    const std::string name = m["name"];
    for (const char* key : {"collision_pct", "ego_deviation_m", "misdetection_pct", "success_pct"}) {
      std::vector<double> v;
      for (const json& one : doc["per_seed"]) {
        for (const json& pm : one["result"]["methods"]) {
          if (pm["name"] != name) continue;
          const json& cell = pm["rows"][pm["final_iteration"].get<size_t>()]["metrics"][key];
          if (cell.is_number()) v.push_back(cell.get<double>());
        }
      }
      const json& got = m["comparison"][key];
      ASSERT_EQ(got["n"].get<size_t>(), v.size()) << name << " " << key;
      if (v.size() < 3) continue;
      const double mean = (v[0] + v[1] + v[2]) / 3;
      double ss = 0;
      for (double x : v) ss += (x - mean) * (x - mean);
      EXPECT_NEAR(got["mean"].get<double>(), mean, 1e-9) << name << " " << key;
      EXPECT_NEAR(got["half_width"].get<double>(), t2 * std::sqrt(ss / 2) / std::sqrt(3.0), 1e-9)
          << name << " " << key;
      ++checked;
    }
  }
  EXPECT_GE(checked, 12);
}

// Every method's rows against the run file's /methods/<m>/metrics datasets; the report
// tool's output (a child process) stays off stdout.
TEST_F(JsonOutput, ReproduceDocumentAgreesWithTheRunFile) {
  const std::string run = Path("run.h5");
  const SplitResult r = Run(std::string(kTinyProtocol) + " --json --out " + run +
                            " --report-dir " + Path("fig"));
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_THAT(r.err, HasSubstr("run file"));
  const json doc = Document(r);
  ASSERT_NO_FATAL_FAILURE(ExpectKeys(doc, {"run_file", "agents", "horizon", "collision_unit",
                                           "calibrated_agents", "methods", "episodes_simulated",
                                           "training_time_s", "wall_time_s", "units_resumed",
                                           "report_dir"}));
  EXPECT_EQ(doc["run_file"], run);
  EXPECT_EQ(doc["report_dir"], Path("fig"));
  EXPECT_EQ(doc["collision_unit"], "episode");
  ASSERT_EQ(doc["methods"].size(), 5u);
  const std::vector<std::pair<const char*, const char*>> metrics = {
      {"collision", "collision_pct"},           {"success", "success_pct"},
      {"ego_deviation", "ego_deviation_m"},     {"other_deviation", "other_deviation_m"},
      {"misdetection", "misdetection_pct"},     {"nav_time", "nav_time_s"}};
  for (const json& m : doc["methods"]) {
    const std::string name = m["name"];
    SCOPED_TRACE(name);
    // The paper has a comparison row for every method but ACI, the online baseline.
    EXPECT_EQ(m["in_paper"], name != "aci");
    EXPECT_EQ(m["paper"].is_object(), name != "aci");
    for (const auto& [dataset, key] : metrics) {
      const std::vector<double> want =
          ReadDataset<double>(run, "/methods/" + name + "/metrics/" + dataset, H5T_NATIVE_DOUBLE);
      ASSERT_EQ(want.size(), m["rows"].size()) << dataset;
      for (size_t i = 0; i < want.size(); ++i) {
        const json& got = m["rows"][i]["metrics"][key];
        if (std::isnan(want[i])) {
          EXPECT_TRUE(got.is_null()) << dataset << " row " << i;
        } else {
          EXPECT_EQ(got.get<double>(), want[i]) << dataset << " row " << i;
        }
      }
    }
    for (const json& row : m["rows"]) {
      ASSERT_EQ(row["q_m"].size(), 2u);
      EXPECT_EQ(row["q_m"][0].size(), 10u);
      EXPECT_EQ(row["metrics"]["misdetection_step_pct"].size(), 10u);
    }
  }
  EXPECT_EQ(doc["methods"][2]["name"], "icp");
  EXPECT_TRUE(doc["methods"][2]["rows"][1]["paper"].is_object()) << "ICP r = 1 is in the paper";
}

// --quiet: not a byte on stdout or stderr from a successful run of any command, and with
// --json only the document.
TEST_F(JsonOutput, QuietPrintsNothingButErrors) {
  const std::string data = Simulate("data.h5", 12, 1);
  const std::string model = Path("model.h5");
  for (const std::string& args : std::vector<std::string>{
           "simulate --episodes 6 --out " + Path("s.h5"),
        "simulate --episodes 6 --out " + Path("s.h5") + " --json",
        "train --data " + data + " --epochs 1 --hidden 4 --layers 1 --test-episodes 8: "
        "--episodes 0:8 --out " + model,
        "calibrate --in " + data, "bench --solvers native --episodes 2 --threads 1",
        "bench --solvers native --episodes 2 --threads 1 --json",
        std::string(kTinyProtocol) + " --methods ncp bcp --no-report --out " + Path("run.h5"),
        "verify " + data + " " + model}) {
    const SplitResult r = Run(args + " --quiet");
    EXPECT_EQ(r.code, 0) << args << ": " << r.err;
    EXPECT_EQ(r.err, "") << args;
    if (args.find("--json") == std::string::npos) {
      EXPECT_EQ(r.out, "") << args;
    } else {
      EXPECT_TRUE(Document(r).is_object()) << args;
    }
  }
  // Errors are still printed, with the same exit status.
  const SplitResult bad = Run("simulate --agents 9 --quiet --out " + Path("x.h5"));
  EXPECT_EQ(bad.code, 2);
  EXPECT_THAT(bad.err, HasSubstr("--agents"));
  std::ofstream(Path("junk.h5")) << "not hdf5";
  const SplitResult damaged = Run("verify --quiet " + Path("junk.h5"));
  EXPECT_EQ(damaged.code, 1);
  EXPECT_EQ(damaged.out, "");
  EXPECT_THAT(damaged.err, HasSubstr("junk.h5: DAMAGED"));
}

// With --json a failure prints no document: stdout stays empty, the message goes to stderr
// and the exit status is the one without --json.
TEST_F(JsonOutput, ErrorsGoToStderrWithTheUsualExitStatus) {
  std::ofstream(Path("junk.h5")) << "not hdf5";
  struct Case {
    std::string args;
    int code;
    std::string message;
  };
  for (const Case& c : std::vector<Case>{
           {"simulate --agents 9 --json --out " + Path("x.h5"), 2, "--agents: expected"},
           {"calibrate --in " + Path("junk.h5") + " --json", 1, "endocp calibrate: failed: "},
           {"train --data " + Path("junk.h5") + " --json --out " + Path("m.h5"), 1,
            "endocp train: failed: "},
           {"bench --compare-checksum --json", 2, "endocp bench: error: "},
           {"reproduce --eps 1.5 --json --out " + Path("r.h5"), 2, "--eps: expected"}}) {
    const SplitResult r = Run(c.args);
    EXPECT_EQ(r.code, c.code) << c.args << ": " << r.err;
    EXPECT_EQ(r.out, "") << c.args;
    EXPECT_THAT(r.err, HasSubstr(c.message)) << c.args;
  }
}

}  // namespace
