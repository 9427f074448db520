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
#include "engine/episode_sets.h"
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
  s.run_aci = false;  // the tests of ACI turn it on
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
  EXPECT_EQ(journal->Remove(), "");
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
  // Runs `s` with 1 and with 2 threads into <stem>1.h5 and <stem>2.h5, expects the same
  // bytes, and returns the second file (its result in `out`).
  std::string RunAtOneAndTwoThreads(ProtocolSettings s, const std::string& stem,
                                    ProtocolResult* out) {
    s.threads = 1;
    const std::string one = RunToFile(s, Path(stem + "1.h5"), nullptr);
    s.threads = 2;
    const std::string two = RunToFile(s, Path(stem + "2.h5"), out);
    EXPECT_EQ(Bytes(one), Bytes(two)) << "the run file depends on the thread count";
    return two;
  }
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
  ProtocolResult r;
  RunAtOneAndTwoThreads(s, "stop", &r);
  ASSERT_EQ(r.methods.size(), 1u);
  const MethodResult& icp = r.methods[0];
  EXPECT_EQ(icp.stop_iteration, 1);
  EXPECT_EQ(icp.final_iteration, 1);
  EXPECT_EQ(icp.rows.size(), 3u);  // r = 0, the stop, one extra
}

TEST_F(Protocol, AnInterruptedRunResumesToTheSameBytes) {
  ProtocolSettings s = Small();
  s.max_iterations = 2;
  s.run_aci = true;  // its set's ACI columns are read back on resume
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
    EXPECT_EQ(journal->Remove(), "");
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

// max_j ‖a_j − b_j‖₂ of rows ra and rb of (rows, N, H) radii, by a plain loop.
double RowChange(const std::vector<double>& a, size_t ra, const std::vector<double>& b, size_t rb,
                 int n, int h) {
  double worst = 0;
  for (int j = 0; j < n; ++j) {
    double sq = 0;
    for (int k = 0; k < h; ++k) {
      const double d = a[(ra * n + j) * h + k] - b[(rb * n + j) * h + k];
      sq += d * d;
    }
    worst = std::max(worst, std::sqrt(sq));
  }
  return worst;
}

// The stop rules, recomputed from the radii the run file stores: a run that never stops
// gives the changes ‖q̂⁽ʳ⁾ − q⁽ʳ⁻¹⁾‖ and ‖q⁽ʳ⁾ − q⁽ʳ⁻¹⁾‖ = γ‖q̂⁽ʳ⁾ − q⁽ʳ⁻¹⁾‖; a φ between the
// two at r = 1 makes the q rule stop there and the q̂ rule later (or never).
TEST_F(Protocol, EachStopRuleStopsWhereItsChangeFirstReachesPhi) {
  ProtocolSettings s = Small();
  s.run_ncp = s.run_bcp = s.run_iscp = false;
  const int n = 2, h = s.episode.horizon(), rows = s.max_iterations + 1;
  std::vector<double> dq_hat(rows, NAN), dq(rows, NAN);
  std::vector<double> q_all;
  {
    const std::string path = RunToFile(s, Path("never.h5"), nullptr);  // φ = 0
    hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
    q_all = Doubles(f, "/methods/icp/q");
    const std::vector<double> q_hat = Doubles(f, "/methods/icp/q_hat");
    ASSERT_EQ(q_all.size(), static_cast<size_t>(rows) * n * h);
    for (int r = 1; r < rows; ++r) {
      dq_hat[r] = RowChange(q_hat, r, q_all, r - 1, n, h);
      dq[r] = RowChange(q_all, r, q_all, r - 1, n, h);
    }
    EXPECT_EQ(IntAttr(f, "/methods/icp", "stop_iteration_qhat"), -1);
    EXPECT_EQ(IntAttr(f, "/methods/icp", "stop_iteration_q"), -1);
    EXPECT_EQ(StringAttr(f, "/", "stop_rule"), "qhat");
    H5Fclose(f);
  }
  ASSERT_LT(dq[1], dq_hat[1]) << "gamma < 1 must make the smoothed change the smaller";
  s.phi = 0.5 * (dq[1] + dq_hat[1]);
  int qhat_stop = -1;  // where the q̂ rule first holds, among the rows of the run above
  for (int r = 1; r < rows && qhat_stop < 0; ++r)
    if (dq_hat[r] <= s.phi) qhat_stop = r;

  s.stop_rule = StopRule::kQ;
  {
    ProtocolResult result;
    const std::string path = RunToFile(s, Path("q.h5"), &result);
    hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
    EXPECT_EQ(StringAttr(f, "/", "stop_rule"), "q");
    EXPECT_EQ(IntAttr(f, "/methods/icp", "stop_iteration"), 1);
    EXPECT_EQ(IntAttr(f, "/methods/icp", "final_iteration"), 1);
    EXPECT_EQ(IntAttr(f, "/methods/icp", "stop_iteration_q"), 1);
    EXPECT_EQ(IntAttr(f, "/methods/icp", "stop_iteration_qhat"), -1) << "not reached by r = 1";
    std::vector<hsize_t> dims;
    const std::vector<double> q = Doubles(f, "/methods/icp/q", &dims);
    EXPECT_EQ(dims[0], 2u) << "the run ends at its stop";
    EXPECT_EQ(q, std::vector<double>(q_all.begin(), q_all.begin() + 2 * n * h));
    H5Fclose(f);
    EXPECT_EQ(result.methods.at(0).stop_iteration_q, 1);
  }
  s.stop_rule = StopRule::kQHat;
  {
    const std::string path = RunToFile(s, Path("qhat.h5"), nullptr);
    hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
    EXPECT_EQ(IntAttr(f, "/methods/icp", "stop_iteration"), qhat_stop);
    EXPECT_EQ(IntAttr(f, "/methods/icp", "stop_iteration_qhat"), qhat_stop);
    EXPECT_EQ(IntAttr(f, "/methods/icp", "stop_iteration_q"), 1) << "the other reading's stop";
    H5Fclose(f);
  }
}

// The rank rule reaches every calibration: with rank = marginal each q̂ is the p-th
// smallest stored score, p the smallest integer with p ≥ (K+1)(1−ε), by counting.
TEST_F(Protocol, MarginalRankCalibratesWithTheCountedOrderStatistic) {
  ProtocolSettings s = Small();
  s.run_ncp = s.run_iscp = false;
  s.max_iterations = 1;
  s.conformal.epsilon = 0.25;  // ε = 1/4: p·4 ≥ (K+1)·3 in integers
  s.conformal.rank = RankRule::kMarginal;
  const std::string path = RunToFile(s, Path("marginal.h5"), nullptr);
  const int n = 2, h = s.episode.horizon();
  hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  EXPECT_EQ(StringAttr(f, "/", "rank"), "marginal");
  for (const std::string m : {"bcp", "icp"}) {
    const std::string cal = m == "bcp" ? "/sets/bcp/cal" : "/sets/icp/iter_1/cal";
    std::vector<hsize_t> sd;
    const std::vector<double> scores = Doubles(f, cal + "/scores", &sd);
    const int64_t k = static_cast<int64_t>(sd[0]);
    int64_t p = 1;
    while (p * 4 < (k + 1) * 3) ++p;
    EXPECT_EQ(Ints(f, "/methods/" + m + "/rank_p")[1], p) << m;
    EXPECT_NE(p, DatasetConditionalRank(k, s.conformal).p) << "the readings must differ here";
    const std::vector<double> q_hat = Doubles(f, "/methods/" + m + "/q_hat");
    for (int step = 0; step < h; ++step) {
      std::vector<double> col;
      for (int64_t e = 0; e < k; ++e) col.push_back(scores[(e * n + 1) * h + step]);
      std::sort(col.begin(), col.end());
      EXPECT_EQ(q_hat[(1 * n + 1) * h + step], col[p - 1]) << m << " k=" << step;
    }
  }
  H5Fclose(f);
}

// ISCP's r = 1 calibration set under each reading, rebuilt episode by episode outside the
// protocol: the predictor iscp_1 stored in the run, q = 0, the set's own scenarios, and
// the agents ignoring each other (ignore) or avoiding each other's predictions
// (interactive). The two readings give different sets.
TEST_F(Protocol, IscpFirstCalibrationCollectsThePolicyOfItsReading) {
  std::vector<double> states[2];
  int which = 0;
  for (IscpFirstCalibration reading :
       {IscpFirstCalibration::kIgnore, IscpFirstCalibration::kInteractive}) {
    SCOPED_TRACE(ToString(reading));
    ProtocolSettings s = Small();
    s.run_ncp = s.run_bcp = s.run_icp = false;
    s.max_iterations = 1;
    s.iscp_first_calibration = reading;
    const std::string path = RunToFile(s, Path(std::string(ToString(reading)) + ".h5"), nullptr);
    hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
    const std::string set = "/sets/iscp/iter_1/cal";
    EXPECT_EQ(StringAttr(f, "/", "iscp_first_calibration"), ToString(reading));
    const std::string description = StringAttr(f, set, "description");
    const bool ignore = reading == IscpFirstCalibration::kIgnore;
    EXPECT_NE(description.find(ignore ? "agents ignore each other" : "pi(q^(0))"),
              std::string::npos) << description;
    states[which] = Doubles(f, set + "/state");
    const std::vector<double> prediction = Doubles(f, set + "/prediction");
    H5Fclose(f);

    EpisodeSettings es = s.episode;
    es.ignore_others = ignore;
    es.set_id = SetId("iscp/iter_1/cal");
    PredictorSettings lstm;
    lstm.kind = PredictorKind::kLstm;
    lstm.lstm_model = LoadLstmModel(path, "/predictors/iscp_1");
    EpisodeWorker worker(es, s.solver, lstm);
    EpisodeRecord rec;
    EpisodeWorker::AllocateRecord(es, rec);
    std::vector<double> want_states, want_prediction;
    for (int64_t e = 0; e < s.iteration_cal; ++e) {
      worker.Run(e, rec);
      want_states.insert(want_states.end(), rec.state.begin(),
                         rec.state.begin() + static_cast<size_t>(rec.num_rows) * 2 * 4);
      want_prediction.insert(want_prediction.end(), rec.prediction.begin(),
                             rec.prediction.begin() + static_cast<size_t>(rec.num_rows) * 2 * es.horizon() * 2);
    }
    EXPECT_EQ(states[which], want_states);
    ASSERT_EQ(prediction.size(), want_prediction.size());
    for (size_t i = 0; i < prediction.size(); ++i) {
      if (std::isnan(want_prediction[i])) {
        ASSERT_TRUE(std::isnan(prediction[i])) << i;
      } else {
        ASSERT_EQ(prediction[i], want_prediction[i]) << i;
      }
    }
    ++which;
  }
  EXPECT_NE(states[0], states[1]);
}

// Every switch away from its default at once: the run finishes and records each one.
// With on_collision = continue the collision figures count the episodes whose agents
// collided at any time (the `collided` flags), not the episodes that ended in one.
TEST_F(Protocol, EveryNonDefaultReadingRunsAndIsRecorded) {
  ProtocolSettings s = Small();
  s.max_iterations = 2;
  s.conformal.rank = RankRule::kMarginal;
  s.stop_rule = StopRule::kQ;
  s.iscp_first_calibration = IscpFirstCalibration::kInteractive;
  s.episode.on_collision = OnCollision::kContinue;
  s.episode.collision_distance = 0.9;
  const std::string path = RunToFile(s, Path("all.h5"), nullptr);
  hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  EXPECT_EQ(StringAttr(f, "/", "rank"), "marginal");
  EXPECT_EQ(StringAttr(f, "/", "stop_rule"), "q");
  EXPECT_EQ(StringAttr(f, "/", "iscp_first_calibration"), "interactive");
  EXPECT_EQ(StringAttr(f, "/", "on_collision"), "continue");
  EXPECT_EQ(DoubleAttr(f, "/", "collision_distance"), 0.9);
  // ISCP's row 0 (agents ignoring each other) collides in most episodes, none of which ends
  // with status `collision` (1) now.
  const std::string test0 = "/sets/iscp/iter_0/test";
  const std::vector<int64_t> collided = Ints(f, test0 + "/collided");  // (E, N)
  const std::vector<int64_t> status = Ints(f, test0 + "/status");
  int episodes_collided = 0;
  for (size_t e = 0; e < status.size(); ++e) {
    EXPECT_NE(status[e], 1) << "episode " << e;
    episodes_collided += collided[2 * e] || collided[2 * e + 1];
  }
  EXPECT_GT(episodes_collided, 0);
  const std::vector<double> collision = Doubles(f, "/methods/iscp/metrics/collision");
  EXPECT_DOUBLE_EQ(collision[0], 100.0 * episodes_collided / static_cast<double>(status.size()));
  H5Fclose(f);
}

TEST_F(Protocol, GammaStudyRunsIcpPerGammaForAFixedNumberOfIterations) {
  ProtocolSettings s = Small();
  s.run_bcp = s.run_icp = s.run_iscp = false;  // NCP and the study
  s.phi = 1e9;              // Δq ≤ φ at the first iteration ...
  s.min_iterations = 3;     // ... but the study runs on to r = 3
  s.max_iterations = 3;
  s.gamma_study = {0.2, 0.9};
  ProtocolResult r;
  const std::string path = RunToFile(s, Path("gamma.h5"), &r);
  ASSERT_EQ(r.methods.size(), 3u);
  EXPECT_EQ(r.methods[0].name, "ncp");
  const int n = 2, h = s.episode.horizon();
  hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  ASSERT_GE(f, 0);
  EXPECT_EQ(StringAttr(f, "/", "gamma_study"), "icp_gamma_0.2,icp_gamma_0.9");
  EXPECT_EQ(StringAttr(f, "/", "methods"), "ncp");
  EXPECT_EQ(IntAttr(f, "/", "min_iterations"), 3);
  for (size_t i = 0; i < 2; ++i) {
    const MethodResult& m = r.methods[1 + i];
    const double gamma = s.gamma_study[i];
    const std::string g = "/methods/" + m.name;
    EXPECT_EQ(m.name, i == 0 ? "icp_gamma_0.2" : "icp_gamma_0.9");
    EXPECT_EQ(m.stop_iteration, 1) << m.name;
    EXPECT_EQ(m.final_iteration, 1) << m.name;
    ASSERT_EQ(m.rows.size(), 4u) << m.name << ": r = 0 and three iterations, past the stop";
    EXPECT_EQ(DoubleAttr(f, g, "gamma"), gamma);
    // q^(r) = (1 − γ) q^(r−1) + γ q̂^(r), recomputed from the stored q̂, from q^(0) = 0.
    const std::vector<double> q = Doubles(f, g + "/q"), q_hat = Doubles(f, g + "/q_hat");
    ASSERT_EQ(q.size(), static_cast<size_t>(4 * n * h));
    std::vector<double> expect(static_cast<size_t>(n * h), 0.0);
    for (size_t x = 0; x < expect.size(); ++x) EXPECT_EQ(q[x], 0.0);
    for (int it = 1; it <= 3; ++it) {
      for (size_t x = 0; x < expect.size(); ++x) {
        const size_t at = static_cast<size_t>(it) * n * h + x;
        if (!std::isfinite(q_hat[at])) continue;  // a capped radius: checked elsewhere
        expect[x] = (1 - gamma) * q[at - n * h] + gamma * q_hat[at];
        EXPECT_NEAR(q[at], expect[x], 1e-12) << m.name << " r=" << it << " x=" << x;
      }
    }
    // Every iteration's calibration and test sets are the study's own.
    for (int it = 1; it <= 3; ++it) {
      std::string path = "/sets/" + m.name;
      for (const std::string& part : {std::string(), "/iter_" + std::to_string(it), std::string("/cal")}) {
        path += part;
        ASSERT_GT(H5Lexists(f, path.c_str(), H5P_DEFAULT), 0) << path;
      }
      EXPECT_EQ(m.rows[it].test_set, "/sets/" + m.name + "/iter_" + std::to_string(it) + "/test");
    }
  }
  H5Fclose(f);
}

// ACI's row: its test set is the shared test scenarios with the ACI columns stored (and only
// there), and every number of /methods/aci is recounted here from those columns.
TEST_F(Protocol, AciRowFollowsFromItsStoredColumnsAtAnyThreadCount) {
  ProtocolSettings s = Small();
  s.run_ncp = s.run_bcp = s.run_icp = s.run_iscp = false;
  s.run_aci = true;
  s.aci.learning_rate = 0.1;
  s.aci.window = 12;
  s.aci.radius_cap = 1.5;
  ProtocolResult result;
  const std::string path = RunAtOneAndTwoThreads(s, "aci", &result);
  ASSERT_EQ(result.methods.size(), 1u);
  EXPECT_EQ(result.methods[0].name, "aci");
  const int n = 2, h = s.episode.horizon();
  hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  ASSERT_GE(f, 0);
  EXPECT_EQ(StringAttr(f, "/", "methods"), "aci");
  const std::string g = "/methods/aci", set = "/sets/aci/test";
  EXPECT_EQ(DoubleAttr(f, g, "aci_eta"), 0.1);
  EXPECT_EQ(IntAttr(f, g, "aci_window"), 12);
  EXPECT_EQ(DoubleAttr(f, g, "aci_cap"), 1.5);
  EXPECT_EQ(DoubleAttr(f, g, "aci_epsilon"), s.conformal.epsilon);
  EXPECT_EQ(IntAttr(f, g, "iterations"), 0);
  EXPECT_EQ(Strings(f, g + "/test_set"), std::vector<std::string>{set});
  EXPECT_EQ(Doubles(f, set + "/start"), Doubles(f, "/sets/ncp/test/start")) << "the test scenarios";
  EXPECT_LE(H5Lexists(f, "/sets/ncp/test/aci_missed", H5P_DEFAULT), 0) << "only ACI sets have them";

  std::vector<hsize_t> md;
  const std::vector<int64_t> missed = Ints(f, set + "/aci_missed");
  const std::vector<double> radius = Doubles(f, set + "/aci_mean_radius", &md);
  const std::vector<int64_t> observed = Ints(f, set + "/aci_observed_errors");
  const std::vector<int64_t> missed_errors = Ints(f, set + "/aci_missed_errors");
  const std::vector<int64_t> offsets = Ints(f, set + "/episode_offset");
  const size_t e_count = static_cast<size_t>(s.test_episodes);
  ASSERT_EQ(md, (std::vector<hsize_t>{e_count, 2, static_cast<hsize_t>(h)}));
  for (size_t e = 0; e < e_count; ++e) {
    const int64_t decisions = offsets[e + 1] - offsets[e] - 1;
    for (int c = 0; c < n * h; ++c) {
      const size_t i = e * n * h + c;
      // Decision t sees its k-step error if t + k is a row of the episode.
      EXPECT_EQ(observed[i], std::max<int64_t>(0, decisions - c % h)) << "e=" << e << " c=" << c;
      EXPECT_EQ(missed[i], missed_errors[i] > 0 ? 1 : 0);
      EXPECT_LE(missed_errors[i], observed[i]);
      EXPECT_GT(radius[i], 0.0);
      EXPECT_LE(radius[i], s.aci.radius_cap);
    }
  }
  // q: the mean radius around agent 1 (the calibrated one), 0 for the ego.
  const std::vector<double> q = Doubles(f, g + "/q");
  const std::vector<double> mis = Doubles(f, g + "/metrics/misdetection_step");
  const std::vector<int64_t> collided = Ints(f, set + "/collided");
  const std::vector<int64_t> success = Ints(f, set + "/success");
  ASSERT_EQ(q.size(), static_cast<size_t>(n * h));
  for (int k = 0; k < h; ++k) {
    double sum = 0;
    int miss = 0;
    for (size_t e = 0; e < e_count; ++e) {
      sum += radius[(e * n + 1) * h + k];
      miss += missed[(e * n + 1) * h + k] != 0;
    }
    EXPECT_NEAR(q[h + k], sum / e_count, 1e-12) << k;
    EXPECT_EQ(q[k], 0.0);
    EXPECT_NEAR(mis[k], 100.0 * miss / e_count, 1e-12) << k;
  }
  int coll = 0, succ = 0;
  for (size_t e = 0; e < e_count; ++e) {
    coll += collided[e * n] != 0 || collided[e * n + 1] != 0;
    succ += success[e] != 0;
  }
  EXPECT_NEAR(Doubles(f, g + "/metrics/collision")[0], 100.0 * coll / e_count, 1e-12);
  EXPECT_NEAR(Doubles(f, g + "/metrics/success")[0], 100.0 * succ / e_count, 1e-12);
  H5Fclose(f);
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
  s = Small();
  s.gamma_study = {0.2, 0.0};
  EXPECT_THROW(s.Validate(), std::invalid_argument);
  s.gamma_study = {0.2, 0.2};
  EXPECT_THROW(s.Validate(), std::invalid_argument);
  s = Small();
  s.min_iterations = -1;
  EXPECT_THROW(s.Validate(), std::invalid_argument);
  s = Small();
  s.run_ncp = s.run_bcp = s.run_icp = s.run_iscp = false;
  s.gamma_study = {0.5};
  EXPECT_NO_THROW(s.Validate()) << "the study alone is a run";
  s = Small();
  s.run_ncp = s.run_bcp = s.run_icp = s.run_iscp = false;
  s.run_aci = true;
  EXPECT_NO_THROW(s.Validate()) << "ACI alone is a run";
  s.aci.window = 0;
  EXPECT_THROW(s.Validate(), std::invalid_argument);
  s.aci.window = 10;
  s.aci.learning_rate = 0;
  EXPECT_THROW(s.Validate(), std::invalid_argument);
  s.aci.learning_rate = 0.05;
  s.aci.enabled = false;  // set per set: its value in the settings does not matter
  EXPECT_NO_THROW(s.Validate());
}

}  // namespace
}  // namespace endocp
