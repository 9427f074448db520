// The protocol (engine/protocol.h) on small runs: every number in the run file is
// recomputed here from the episode sets stored beside it (sorting for the order
// statistic, the smoothing formula, counting for misdetection), the stop rule and the
// shared test scenarios are checked, and the file is byte-identical across thread counts.
#include "engine/protocol.h"

#include <hdf5.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <limits>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "calibration/conformal.h"
#include "engine/h5_output.h"
#include "engine/journal.h"
#include "predictors/lstm_model.h"

namespace endocp {
namespace {

namespace fs = std::filesystem;

// ---------------------------------------------------------------- raw HDF5 reading

std::vector<hsize_t> Dims(hid_t d) {
  hid_t sp = H5Dget_space(d);
  std::vector<hsize_t> dims(H5Sget_simple_extent_ndims(sp));
  H5Sget_simple_extent_dims(sp, dims.data(), nullptr);
  H5Sclose(sp);
  return dims;
}

std::vector<double> Doubles(hid_t f, const std::string& path, std::vector<hsize_t>* dims = nullptr) {
  hid_t d = H5Dopen2(f, path.c_str(), H5P_DEFAULT);
  EXPECT_GE(d, 0) << path;
  if (d < 0) return {};
  const std::vector<hsize_t> dd = Dims(d);
  size_t n = 1;
  for (hsize_t x : dd) n *= x;
  std::vector<double> v(n);
  H5Dread(d, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data());
  H5Dclose(d);
  if (dims) *dims = dd;
  return v;
}

std::vector<int64_t> Ints(hid_t f, const std::string& path) {
  hid_t d = H5Dopen2(f, path.c_str(), H5P_DEFAULT);
  EXPECT_GE(d, 0) << path;
  if (d < 0) return {};
  size_t n = 1;
  for (hsize_t x : Dims(d)) n *= x;
  std::vector<int64_t> v(n);
  H5Dread(d, H5T_NATIVE_INT64, H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data());
  H5Dclose(d);
  return v;
}

std::vector<std::string> Strings(hid_t f, const std::string& path) {
  hid_t d = H5Dopen2(f, path.c_str(), H5P_DEFAULT);
  hid_t t = H5Dget_type(d);
  const size_t width = H5Tget_size(t);
  const hsize_t n = Dims(d)[0];
  std::string buf(width * n, '\0');
  H5Dread(d, t, H5S_ALL, H5S_ALL, H5P_DEFAULT, buf.data());
  H5Tclose(t);
  H5Dclose(d);
  std::vector<std::string> out;
  for (hsize_t i = 0; i < n; ++i) out.emplace_back(buf.substr(i * width, width).c_str());
  return out;
}

int64_t IntAttr(hid_t f, const std::string& obj, const char* name) {
  int64_t v = -999;
  hid_t a = H5Aopen_by_name(f, obj.c_str(), name, H5P_DEFAULT, H5P_DEFAULT);
  H5Aread(a, H5T_NATIVE_INT64, &v);
  H5Aclose(a);
  return v;
}

double DoubleAttr(hid_t f, const std::string& obj, const char* name) {
  double v = NAN;
  hid_t a = H5Aopen_by_name(f, obj.c_str(), name, H5P_DEFAULT, H5P_DEFAULT);
  H5Aread(a, H5T_NATIVE_DOUBLE, &v);
  H5Aclose(a);
  return v;
}

std::string StringAttr(hid_t f, const std::string& obj, const char* name) {
  hid_t a = H5Aopen_by_name(f, obj.c_str(), name, H5P_DEFAULT, H5P_DEFAULT);
  hid_t t = H5Aget_type(a);
  std::string s(H5Tget_size(t), '\0');
  H5Aread(a, t, s.data());
  H5Tclose(t);
  H5Aclose(a);
  return s.c_str();
}

std::string Bytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), {}};
}

// ---------------------------------------------------------------- settings

ProtocolSettings Small() {
  ProtocolSettings s;
  s.episode.scenario.num_agents = 2;
  s.episode.scenario.circle_diameter = 10.0;
  s.episode.q.assign(2 * s.episode.horizon(), 0.0);
  s.episode.seed = 17;
  s.train.model.num_layers = 1;
  s.train.model.hidden = 6;
  s.train.epochs = 1;
  s.conformal.epsilon = 0.3;
  s.conformal.delta = 0.2;
  s.tune_episodes = 16;
  s.cal_episodes = 20;
  s.iteration_cal = 16;
  s.iteration_tune = 8;
  s.test_episodes = 8;
  s.max_iterations = 3;
  s.phi = 0.0;  // never stops: every iterative method runs to the cap
  s.threads = 2;
  return s;
}

std::string RunToFile(const ProtocolSettings& s, const std::string& path, ProtocolResult* out) {
  auto journal = RunJournal::Open(path, {"test", "config"}, false);
  auto output = H5Output::Create(path, H5Settings{});
  RunProvenance prov;
  prov.version = "test";
  prov.seed = s.episode.seed;
  output->WriteProvenance(prov);
  ProtocolResult r = RunProtocol(s, *journal, *output, {}, nullptr);
  EXPECT_FALSE(r.cancelled);
  output->Commit();
  journal->Remove();
  if (out) *out = std::move(r);
  return path;
}

class Protocol : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("endocp_protocol_" + std::to_string(getpid()));
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  std::string Path(const std::string& n) const { return (dir_ / n).string(); }
  fs::path dir_;
};

// ---------------------------------------------------------------- tests

TEST(ProtocolEvaluate, CountsInThePapersUnits) {
  // Three agents, H = 2, q = 0.5 for every calibrated agent and step; agents 1 and 2 are
  // calibrated, every agent uses CP.
  const int n = 3, h = 2;
  auto ep = [&](int8_t status, int8_t success, std::vector<int8_t> coll, std::vector<int8_t> goal,
                std::vector<double> nav, std::vector<double> dev, std::vector<double> scores) {
    EpisodeSummary e;
    e.status = status;
    e.success = success;
    e.collided = coll;
    e.reached_goal = goal;
    e.nav_time = nav;
    e.deviation = dev;
    e.scores = scores;
    return e;
  };
  const std::vector<EpisodeSummary> eps{
      ep(0, 1, {0, 0, 0}, {1, 1, 1}, {5, 6, 7}, {0.1, 0.2, 0.3}, {9, 9, 0.6, 0.1, 0.2, 0.7}),
      ep(1, 0, {1, 1, 0}, {0, 0, 1}, {NAN, NAN, 4}, {0.5, 0.0, 0.1}, {9, 9, 0.1, 0.1, 0.1, 0.1}),
      ep(2, 1, {0, 0, 0}, {1, 0, 1}, {8, NAN, 9}, {0.3, 0.4, 0.0}, {9, 9, 0.5, 0.51, 0.9, 0.9}),
  };
  const std::vector<double> q(n * h, 0.5);
  const EvaluationMetrics m = Evaluate(eps, n, h, q, {1, 2}, {0, 1, 2}, true);
  EXPECT_EQ(m.episodes, 3);
  EXPECT_DOUBLE_EQ(m.collision, 100.0 * 2 / 9);         // 2 of 9 (episode, agent) pairs
  EXPECT_DOUBLE_EQ(m.collision_episode, 100.0 / 3);     // 1 of 3 episodes
  EXPECT_DOUBLE_EQ(m.success, 200.0 / 3);
  EXPECT_DOUBLE_EQ(m.nav_time, (5 + 6 + 7 + 8 + 9) / 5.0);  // CP agents at goal, successful eps
  EXPECT_DOUBLE_EQ(m.ego_deviation, (0.1 + 0.5 + 0.3) / 3);
  EXPECT_DOUBLE_EQ(m.other_deviation, (0.2 + 0.3 + 0.0 + 0.1 + 0.4 + 0.0) / 6);
  // Step 1: agent 1 {0.6, 0.1, 0.5} → 1 above 0.5; agent 2 {0.2, 0.1, 0.9} → 1. 2 of 6.
  // Step 2: agent 1 {0.1, 0.1, 0.51} → 1; agent 2 {0.7, 0.1, 0.9} → 2. 3 of 6.
  ASSERT_EQ(m.misdetection_step.size(), 2u);
  EXPECT_DOUBLE_EQ(m.misdetection_step[0], 100.0 * 2 / 6);
  EXPECT_DOUBLE_EQ(m.misdetection_step[1], 100.0 * 3 / 6);
  EXPECT_DOUBLE_EQ(m.misdetection, (100.0 * 2 / 6 + 100.0 * 3 / 6) / 2);
  EXPECT_EQ(m.status_count, (std::vector<int64_t>{1, 1, 1, 0}));
  // Per-episode collisions for two agents; q = 0 gives no misdetection figure.
  const EvaluationMetrics m2 = Evaluate(eps, n, h, std::vector<double>(n * h, 0.0), {1, 2}, {0},
                                        false);
  EXPECT_DOUBLE_EQ(m2.collision, 100.0 / 3);
  EXPECT_TRUE(std::isnan(m2.misdetection));
  EXPECT_DOUBLE_EQ(m2.nav_time, (5 + 8) / 2.0);  // the ego only
}

TEST_F(Protocol, RunFileNumbersFollowFromItsEpisodeSets) {
  const ProtocolSettings s = Small();
  ProtocolResult result;
  const std::string path = RunToFile(s, Path("run.h5"), &result);
  const int n = 2, h = s.episode.horizon();
  hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  ASSERT_GE(f, 0);
  EXPECT_EQ(StringAttr(f, "/", "format"), "endocp-run");
  EXPECT_EQ(StringAttr(f, "/", "methods"), "ncp,bcp,icp,iscp");
  EXPECT_EQ(IntAttr(f, "/", "num_agents"), n);
  ASSERT_EQ(result.calibrated_agents, std::vector<int>{1});  // only the ego uses CP

  // Every test set holds the same scenarios.
  const std::vector<double> starts = Doubles(f, "/sets/ncp/test/start");
  for (const char* t : {"/sets/bcp/test/start", "/sets/icp/iter_2/test/start",
                        "/sets/iscp/iter_0/test/start", "/sets/iscp/iter_3/test/start"}) {
    EXPECT_EQ(Doubles(f, t), starts) << t;
  }
  EXPECT_NE(Doubles(f, "/sets/icp/iter_1/cal/start"), Doubles(f, "/sets/icp/iter_2/cal/start"));

  for (const std::string m : {"bcp", "icp", "iscp"}) {
    const std::string g = "/methods/" + m;
    // γ from the settings, not from the file: BCP deploys its one estimate (γ = 1).
    const double gamma = m == "icp" ? s.gamma_icp : m == "iscp" ? s.gamma_iscp : 1.0;
    EXPECT_EQ(DoubleAttr(f, g, "gamma"), gamma) << m;
    const std::vector<double> w1_step = Doubles(f, g + "/w1");
    const std::vector<double> contraction = Doubles(f, g + "/contraction");
    std::vector<hsize_t> qd;
    const std::vector<double> q = Doubles(f, g + "/q", &qd);
    const std::vector<double> q_hat = Doubles(f, g + "/q_hat");
    const std::vector<double> dq = Doubles(f, g + "/delta_q");
    const std::vector<double> w1 = Doubles(f, g + "/w1_norm");
    const std::vector<int64_t> p = Ints(f, g + "/rank_p");
    const std::vector<std::string> tests = Strings(f, g + "/test_set");
    const std::vector<double> mis = Doubles(f, g + "/metrics/misdetection_step");
    const int rows = m == "bcp" ? 2 : s.max_iterations + 1;
    ASSERT_EQ(qd, (std::vector<hsize_t>{static_cast<hsize_t>(rows), 2, static_cast<hsize_t>(h)})) << m;
    EXPECT_EQ(IntAttr(f, g, "stop_iteration"), -1) << m;
    EXPECT_EQ(IntAttr(f, g, "final_iteration"), rows - 1) << m;
    for (int k = 0; k < n * h; ++k) EXPECT_EQ(q[k], 0.0);  // q⁽⁰⁾ = 0
    EXPECT_TRUE(std::isnan(dq[0]));
    for (int r = 1; r < rows; ++r) {
      const std::string cal =
          m == "bcp" ? "/sets/bcp/cal" : "/sets/" + m + "/iter_" + std::to_string(r) + "/cal";
      std::vector<hsize_t> sd;
      const std::vector<double> scores = Doubles(f, cal + "/scores", &sd);
      const size_t kcount = sd[0];
      const ConformalRankChoice rank = DatasetConditionalRank(kcount, s.conformal);
      ASSERT_FALSE(rank.too_small()) << "the test's K and (eps, delta) must give a finite radius";
      EXPECT_EQ(p[r], rank.p);
      double sq = 0;
      for (int k = 0; k < h; ++k) {
        // Order statistic by sorting the stored scores of predicted agent 1.
        std::vector<double> col;
        for (size_t e = 0; e < kcount; ++e) col.push_back(scores[(e * n + 1) * h + k]);
        std::sort(col.begin(), col.end());
        const size_t cell = (static_cast<size_t>(r) * n + 1) * h + k;
        const size_t prev = (static_cast<size_t>(r - 1) * n + 1) * h + k;
        EXPECT_DOUBLE_EQ(q_hat[cell], col[p[r] - 1]) << m << " r=" << r << " k=" << k;
        EXPECT_NEAR(q[cell], (1 - gamma) * q[prev] + gamma * q_hat[cell], 1e-12);
        EXPECT_EQ(q[(static_cast<size_t>(r) * n + 0) * h + k], 0.0);  // the ego is not calibrated
        sq += (q_hat[cell] - q[prev]) * (q_hat[cell] - q[prev]);
      }
      EXPECT_NEAR(dq[r], std::sqrt(sq), 1e-12);
      EXPECT_EQ(std::isnan(w1[r]), m == "bcp" || r == 1) << m << " r=" << r;
      if (m != "bcp" && r >= 2) {
        // W1 between successive calibration sets of agent 1, per step: for two samples of
        // equal size, the mean distance between their sorted values.
        const std::string before = "/sets/" + m + "/iter_" + std::to_string(r - 1) + "/cal/scores";
        std::vector<hsize_t> bd;
        const std::vector<double> prior = Doubles(f, before, &bd);
        ASSERT_EQ(bd[0], sd[0]);
        double w1_sq = 0;
        for (int k = 0; k < h; ++k) {
          std::vector<double> now_k, before_k;
          for (size_t e = 0; e < kcount; ++e) {
            now_k.push_back(scores[(e * n + 1) * h + k]);
            before_k.push_back(prior[(e * n + 1) * h + k]);
          }
          std::sort(now_k.begin(), now_k.end());
          std::sort(before_k.begin(), before_k.end());
          double w = 0;
          for (size_t e = 0; e < kcount; ++e) w += std::abs(now_k[e] - before_k[e]);
          w /= static_cast<double>(kcount);
          EXPECT_NEAR(w1_step[(static_cast<size_t>(r) * n + 1) * h + k], w, 1e-12) << m << " r=" << r;
          w1_sq += w * w;
        }
        EXPECT_NEAR(w1[r], std::sqrt(w1_sq), 1e-12) << m << " r=" << r;
        EXPECT_NEAR(contraction[r], dq[r] / dq[r - 1], 1e-12) << m << " r=" << r;
      }
      // Misdetection recounted from the test set's scores and the deployed radii.
      std::vector<hsize_t> td;
      const std::vector<double> ts = Doubles(f, tests[r] + "/scores", &td);
      for (int k = 0; k < h; ++k) {
        int miss = 0;
        for (size_t e = 0; e < td[0]; ++e)
          miss += ts[(e * n + 1) * h + k] > q[(static_cast<size_t>(r) * n + 1) * h + k] + 1e-9;
        EXPECT_NEAR(mis[static_cast<size_t>(r) * h + k], 100.0 * miss / td[0], 1e-12);
      }
    }
  }
  H5Fclose(f);

  // The predictors are stored and read back as models.
  for (const char* g : {"/predictors/bcp", "/predictors/iscp_1", "/predictors/iscp_3"}) {
    const auto model = LoadLstmModel(path, g);
    ASSERT_NE(model, nullptr) << g;
    EXPECT_EQ(model->hidden(), 6);
  }
}

TEST_F(Protocol, StopRuleExtraIterationsAndThreadCountIndependence) {
  ProtocolSettings s = Small();
  s.run_ncp = s.run_bcp = s.run_iscp = false;
  s.phi = 1e9;             // Δq ≤ φ at the first iteration
  s.extra_iterations = 1;  // and one more past it
  s.threads = 1;
  const std::string a = RunToFile(s, Path("a.h5"), nullptr);
  s.threads = 2;
  ProtocolResult r;
  const std::string b = RunToFile(s, Path("b.h5"), &r);
  EXPECT_EQ(Bytes(a), Bytes(b)) << "the run file depends on the thread count";
  ASSERT_EQ(r.methods.size(), 1u);
  const MethodResult& icp = r.methods[0];
  EXPECT_EQ(icp.stop_iteration, 1);
  EXPECT_EQ(icp.final_iteration, 1);
  EXPECT_EQ(icp.rows.size(), 3u);  // r = 0, the stop, one extra
}

TEST_F(Protocol, AnInterruptedRunResumesToTheSameBytes) {
  ProtocolSettings s = Small();
  s.max_iterations = 2;
  const std::string clean = RunToFile(s, Path("clean.h5"), nullptr);
  // Interrupt after a varying number of progress reports, resume, repeat until done.
  const std::string path = Path("resumed.h5");
  int interruptions = 0;
  for (int attempt = 0; attempt < 40; ++attempt) {
    auto journal = RunJournal::Open(path, {"test", "config"}, attempt > 0);
    EXPECT_EQ(journal->resumed(), attempt > 0);
    auto output = H5Output::Create(path, H5Settings{});
    output->WriteProvenance(RunProvenance{"test", "", "", "", s.episode.seed, "", "", ""});
    std::atomic<bool> cancel{false};
    int reports = 0;
    ProtocolObserver obs;
    obs.progress = [&](int64_t, int64_t, const std::string&) {
      if (++reports == 7 + 5 * attempt) cancel = true;
    };
    const ProtocolResult r = RunProtocol(s, *journal, *output, obs, &cancel);
    if (r.cancelled) {
      ++interruptions;
      EXPECT_FALSE(fs::exists(path));
      continue;
    }
    if (attempt > 0) {
      EXPECT_GT(r.units_resumed, 0);
    }
    output->Commit();
    journal->Remove();
    break;
  }
  EXPECT_GE(interruptions, 3);
  EXPECT_EQ(Bytes(path), Bytes(clean)) << "a resumed run differs from an uninterrupted one";
  EXPECT_FALSE(fs::exists(path + ".parts"));
}

TEST_F(Protocol, ResumeRefusesAnotherConfigurationOrVersion) {
  const std::string path = Path("r.h5");
  { auto j = RunJournal::Open(path, {"endocp 1 (abc)", "[reproduce]\nseed = 1\n"}, false); }
  try {
    RunJournal::Open(path, {"endocp 1 (abc)", "[reproduce]\nseed = 2\n"}, true);
    ADD_FAILURE() << "resumed with another seed";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("seed = 1"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("configuration"), std::string::npos) << e.what();
  }
  try {
    RunJournal::Open(path, {"endocp 2 (def)", "[reproduce]\nseed = 1\n"}, true);
    ADD_FAILURE() << "resumed with another version";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("version"), std::string::npos) << e.what();
  }
  // Without --resume an existing journal is never silently overwritten.
  EXPECT_THROW(RunJournal::Open(path, {"endocp 1 (abc)", "[reproduce]\nseed = 1\n"}, false),
               std::invalid_argument);
  EXPECT_NO_THROW(RunJournal::Open(path, {"endocp 1 (abc)", "[reproduce]\nseed = 1\n"}, true));
}

TEST_F(Protocol, TooSmallCalibrationSetsDeployTheCapAndSayWhy) {
  ProtocolSettings s = Small();
  s.run_ncp = s.run_icp = s.run_iscp = false;
  s.conformal.epsilon = 0.01;  // K = 20 cannot give a 99% bound
  s.radius_cap = 3.0;
  auto journal = RunJournal::Open(Path("small.h5"), {"test", "config"}, false);
  auto output = H5Output::Create(Path("small.h5"), H5Settings{});
  std::vector<std::string> log;
  ProtocolObserver obs;
  obs.log = [&](const std::string& line) { log.push_back(line); };
  const ProtocolResult r = RunProtocol(s, *journal, *output, obs, nullptr);
  ASSERT_EQ(r.methods.size(), 1u);
  const IterationResult& row = r.methods[0].rows.at(1);
  EXPECT_TRUE(std::isinf(row.q_hat[s.episode.horizon()]));
  EXPECT_EQ(row.q[s.episode.horizon()], 3.0);
  bool said = false;
  for (const std::string& l : log) said |= l.find("calibration set too small") != std::string::npos;
  EXPECT_TRUE(said);
}

TEST(ProtocolSettings, RejectsBadValues) {
  ProtocolSettings s = Small();
  s.gamma_icp = 0.0;
  EXPECT_THROW(s.Validate(), std::invalid_argument);
  s = Small();
  s.test_episodes = 0;
  EXPECT_THROW(s.Validate(), std::invalid_argument);
  s = Small();
  s.run_ncp = s.run_bcp = s.run_icp = s.run_iscp = false;
  EXPECT_THROW(s.Validate(), std::invalid_argument);
  s = Small();
  s.phi = NAN;
  EXPECT_THROW(s.Validate(), std::invalid_argument);
}

}  // namespace
}  // namespace endocp
