#include "engine/run_file.h"

#include <cstdint>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

#include <fmt/format.h>

#include "engine/episode_record.h"

namespace endocp {
namespace {

template <class T>
void Append(std::vector<T>& column, T value) {
  column.push_back(value);
}
template <class T, class U>
void Append(std::vector<T>& column, const std::vector<U>& values) {
  column.insert(column.end(), values.begin(), values.end());
}

// What a run-file column says about itself: its units, a line for people and its axes,
// given as the scale datasets of the method's group ("iteration", "agent", "step",
// "end_status").
struct ColumnMeta {
  const char* units;
  const char* long_name;
  std::vector<const char*> axes;
};

// The dataset `path` of shape `dims` (leading dimension = one row per iteration), holding
// field(r) of every iteration r in order, described by `meta`; the scales are in `scales`.
template <class T, class Field>
void WriteColumn(H5Content& out, const std::string& path, const std::vector<int64_t>& dims,
                 const std::vector<IterationResult>& iterations, Field field,
                 const ColumnMeta& meta, const std::string& scales) {
  std::vector<T> column;
  for (const IterationResult& r : iterations) Append(column, field(r));
  if constexpr (std::is_same_v<T, double>) {
    out.WriteDoubles(path, dims, column);
  } else {
    out.WriteInts(path, dims, column);
  }
  std::vector<std::string> scale_paths;
  for (const char* axis : meta.axes) scale_paths.push_back(scales + "/" + axis);
  out.DescribeArray(path, meta.units, meta.long_name, scale_paths);
}

// The coordinates of a method's rows, agents, steps and end statuses, as dimension scales.
void WriteMethodScales(H5Content& out, const std::string& g, int64_t rows, int64_t n,
                       int64_t h) {
  auto range = [](int64_t first, int64_t count) {
    std::vector<int64_t> v(static_cast<size_t>(count));
    for (int64_t i = 0; i < count; ++i) v[static_cast<size_t>(i)] = first + i;
    return v;
  };
  out.WriteInts(g + "/iteration", {rows}, range(0, rows));
  out.WriteInts(g + "/agent", {n}, range(0, n));
  out.WriteInts(g + "/step", {h}, range(1, h));
  std::vector<std::string> statuses;
  for (int s = 0; s < kNumEpisodeStatus; ++s) {
    statuses.push_back(ToString(static_cast<EpisodeStatus>(s)));
  }
  out.WriteStrings(g + "/end_status", statuses);
  const std::pair<const char*, const char*> scales[] = {
      {"iteration", "row r: the policy deployed with the radii q of iteration r (0: q = 0)"},
      {"agent", "agent index i (0 is the ego agent)"},
      {"step", "prediction step k: time t + k dt"},
      {"end_status", "why a test episode ended"},
  };
  for (const auto& [name, long_name] : scales) {
    out.MarkScale(g + "/" + name);
    out.DescribeArray(g + "/" + name, "1", long_name, {});
  }
}

// One row per iteration: radii, estimates, Δq, W₁, the rank choice and the test set.
void WriteIterations(H5Content& out, const std::string& g,
                     const std::vector<IterationResult>& its, int64_t n, int64_t h) {
  const int64_t rows = static_cast<int64_t>(its.size());
  using R = const IterationResult&;
  const std::vector<const char*> rnh = {"iteration", "agent", "step"}, r1 = {"iteration"};
  WriteColumn<double>(out, g + "/q", {rows, n, h}, its, [](R r) { return r.q; },
                      {"m", "CP radius q_jk deployed at row r", rnh}, g);
  WriteColumn<double>(out, g + "/q_hat", {rows, n, h}, its, [](R r) { return r.q_hat; },
                      {"m", "CP estimate behind row r; NaN at row 0", rnh}, g);
  WriteColumn<double>(out, g + "/w1", {rows, n, h}, its, [](R r) { return r.w1; },
                      {"m", "empirical W1 between the calibration scores of rows r and r - 1",
                       rnh},
                      g);
  WriteColumn<double>(out, g + "/delta_q", {rows}, its, [](R r) { return r.delta_q; },
                      {"m", "largest change of the radii from row r - 1 over calibrated agents",
                       r1},
                      g);
  WriteColumn<double>(out, g + "/w1_norm", {rows}, its, [](R r) { return r.w1_norm; },
                      {"m", "largest norm of w1 over calibrated agents", r1}, g);
  WriteColumn<double>(out, g + "/contraction", {rows}, its, [](R r) { return r.contraction; },
                      {"1", "delta_q of row r over delta_q of row r - 1", r1}, g);
  WriteColumn<int64_t>(out, g + "/rank_k", {rows}, its, [](R r) { return r.rank.k; },
                       {"1", "calibration scores K of the order statistic", r1}, g);
  WriteColumn<int64_t>(out, g + "/rank_v", {rows}, its, [](R r) { return r.rank.v; },
                       {"1", "v of the order statistic", r1}, g);
  WriteColumn<int64_t>(out, g + "/rank_p", {rows}, its, [](R r) { return r.rank.p; },
                       {"1", "rank p of the order statistic", r1}, g);
  WriteColumn<double>(out, g + "/eps_effective", {rows}, its,
                      [](R r) { return r.rank.epsilon_effective; },
                      {"1", "effective miscoverage v / (K + 1)", r1}, g);
  std::vector<std::string> test;
  for (R r : its) test.push_back(r.test_set);
  out.WriteStrings(g + "/test_set", test);
  out.DescribeArray(g + "/test_set", "1", "group of row r's test set", {g + "/iteration"});
}

// One row per iteration: the test set's evaluation metrics.
void WriteMetrics(H5Content& out, const std::string& g, const std::vector<IterationResult>& its,
                  int64_t h) {
  const std::string mg = g + "/metrics";
  const int64_t rows = static_cast<int64_t>(its.size());
  using R = const IterationResult&;
  const std::vector<const char*> r1 = {"iteration"};
  WriteColumn<double>(out, mg + "/collision", {rows}, its, [](R r) { return r.metrics.collision; },
                      {"%", "collisions, in the unit of the root's collision_unit", r1}, g);
  WriteColumn<double>(out, mg + "/collision_episode", {rows}, its,
                      [](R r) { return r.metrics.collision_episode; },
                      {"%", "test episodes with a collision", r1}, g);
  WriteColumn<double>(out, mg + "/success", {rows}, its, [](R r) { return r.metrics.success; },
                      {"%", "test episodes with the ego at its goal and no collision", r1}, g);
  WriteColumn<double>(out, mg + "/nav_time", {rows}, its, [](R r) { return r.metrics.nav_time; },
                      {"s", "navigation time of CP-using agents in successful episodes", r1}, g);
  WriteColumn<double>(out, mg + "/ego_deviation", {rows}, its,
                      [](R r) { return r.metrics.ego_deviation; },
                      {"m", "mean deviation of agent 0", r1}, g);
  WriteColumn<double>(out, mg + "/other_deviation", {rows}, its,
                      [](R r) { return r.metrics.other_deviation; },
                      {"m", "mean deviation of agents 1 to N - 1", r1}, g);
  WriteColumn<double>(out, mg + "/misdetection", {rows}, its,
                      [](R r) { return r.metrics.misdetection; },
                      {"%", "mean of misdetection_step; NaN at rows with q = 0", r1}, g);
  WriteColumn<double>(out, mg + "/misdetection_step", {rows, h}, its,
                      [](R r) { return r.metrics.misdetection_step; },
                      {"%", "(test episode, calibrated agent) pairs with U_jk > q_jk at step k",
                       {"iteration", "step"}},
                      g);
  WriteColumn<int64_t>(out, mg + "/episodes", {rows}, its,
                       [](R r) { return static_cast<int64_t>(r.metrics.episodes); },
                       {"1", "test episodes", r1}, g);
  WriteColumn<int64_t>(out, mg + "/status_count", {rows, kNumEpisodeStatus}, its,
                       [](R r) { return r.metrics.status_count; },
                       {"1", "test episodes per end status", {"iteration", "end_status"}}, g);
}

// /methods/<name>: its attributes, the coordinates, then the iteration and metric columns.
void WriteMethod(H5Content& out, const MethodResult& m, int n, int h) {
  const std::string g = "/methods/" + m.name;
  out.SetDoubleAttr(g, "gamma", m.gamma);
  out.SetIntAttr(g, "iterations", static_cast<int64_t>(m.rows.size()) - 1);
  out.SetIntAttr(g, "stop_iteration", m.stop_iteration);
  out.SetIntAttr(g, "final_iteration", m.final_iteration);
  out.SetIntAttr(g, "stop_iteration_qhat", m.stop_iteration_qhat);
  out.SetIntAttr(g, "stop_iteration_q", m.stop_iteration_q);
  WriteMethodScales(out, g, static_cast<int64_t>(m.rows.size()), n, h);
  WriteIterations(out, g, m.rows, n, h);
  WriteMetrics(out, g, m.rows, h);
}

// The online radii's settings, as the aci method ran them.
void WriteAciAttributes(H5Content& out, const ProtocolSettings& s, const std::string& g) {
  out.SetDoubleAttr(g, "aci_epsilon", s.conformal.epsilon);
  out.SetDoubleAttr(g, "aci_eta", s.aci.learning_rate);
  out.SetIntAttr(g, "aci_window", s.aci.window);
  out.SetDoubleAttr(g, "aci_cap", s.aci.radius_cap);
}

void WriteRootAttributes(H5Content& out, const ProtocolSettings& s, const ProtocolResult& r) {
  const int n = r.num_agents;
  out.SetStringAttr("/", "format", kRunFileFormat);
  out.SetIntAttr("/", "num_agents", n);
  out.SetIntAttr("/", "horizon", r.horizon);
  out.SetDoubleAttr("/", "epsilon", s.conformal.epsilon);
  out.SetDoubleAttr("/", "delta", s.conformal.delta);
  out.SetDoubleAttr("/", "phi", s.phi);
  out.SetStringAttr("/", "score_mode", s.score_mode == ScoreMode::kJoint ? "joint" : "per-agent");
  out.SetStringAttr("/", "rank", ToString(s.conformal.rank));
  out.SetStringAttr("/", "stop_rule", ToString(s.stop_rule));
  out.SetStringAttr("/", "iscp_first_calibration", ToString(s.iscp_first_calibration));
  out.SetStringAttr("/", "on_collision", ToString(s.episode.on_collision));
  out.SetDoubleAttr("/", "collision_distance", s.episode.collision_distance);
  out.SetIntArrayAttr("/", "calibrated_agents",
                      std::vector<int64_t>(r.calibrated_agents.begin(), r.calibrated_agents.end()));
  out.SetStringAttr("/", "collision_unit", n > 2 ? "agent-episode" : "episode");
  std::string methods;
  for (auto [on, name] : {std::pair{s.run_ncp, "ncp"}, std::pair{s.run_bcp, "bcp"},
                          std::pair{s.run_icp, "icp"}, std::pair{s.run_iscp, "iscp"},
                          std::pair{s.run_aci, kAciMethod}}) {
    if (on) methods += (methods.empty() ? "" : ",") + std::string(name);
  }
  out.SetStringAttr("/", "methods", methods);
  std::string study;  // the γ study's methods, apart from `methods` (the paper's four)
  for (double gamma : s.gamma_study) study += (study.empty() ? "" : ",") + GammaStudyName(gamma);
  out.SetStringAttr("/", "gamma_study", study);
  out.SetIntAttr("/", "min_iterations", s.min_iterations);
}

}  // namespace

void WriteRunFile(H5Content& out, const ProtocolSettings& settings, const ProtocolResult& result,
                  const std::vector<protocol::UnitCopy>& units) {
  WriteRootAttributes(out, settings, result);
  for (const protocol::UnitCopy& c : units) out.CopyGroup(c.file, c.src, c.dst);
  for (const MethodResult& m : result.methods) {
    WriteMethod(out, m, result.num_agents, result.horizon);
    if (m.name == kAciMethod) WriteAciAttributes(out, settings, "/methods/" + m.name);
  }
}

}  // namespace endocp
