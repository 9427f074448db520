#include "tools/endocp/summary_json.h"

#include <cctype>
#include <cmath>

#include "tools/endocp/paper_tables.h"

namespace endocp::cli {
namespace {

using json = nlohmann::ordered_json;

// {"name": count} for every status of an enum with ToString, in the enum's order.
template <class Status, class Counts>
json StatusCounts(const Counts& counts, int n) {
  json out = json::object();
  for (int s = 0; s < n; ++s)
    out[ToString(static_cast<Status>(s))] = s < static_cast<int>(counts.size()) ? counts[s] : 0;
  return out;
}

// (N, H) row-major values as N arrays of H numbers.
json Matrix(const std::vector<double>& v, int rows, int cols) {
  json out = json::array();
  for (int i = 0; i < rows; ++i) {
    json row = json::array();
    for (int k = 0; k < cols; ++k) {
      const size_t at = static_cast<size_t>(i) * cols + k;
      row.push_back(at < v.size() ? JsonNumber(v[at]) : json(nullptr));
    }
    out.push_back(std::move(row));
  }
  return out;
}

json Numbers(const std::vector<double>& v) {
  json out = json::array();
  for (double x : v) out.push_back(JsonNumber(x));
  return out;
}

json PaperJson(const PaperMetrics& m) {
  return {{"collision_pct", JsonNumber(m.collision)},
          {"ego_deviation_m", JsonNumber(m.ego_deviation)},
          {"other_deviation_m", JsonNumber(m.other_deviation)},
          {"misdetection_pct", JsonNumber(m.misdetection)},
          {"nav_time_s", JsonNumber(m.nav_time)},
          {"success_pct", JsonNumber(m.success)}};
}

json MetricsJson(const EvaluationMetrics& m) {
  return {{"episodes", m.episodes},
          {"collision_pct", JsonNumber(m.collision)},
          {"collision_episode_pct", JsonNumber(m.collision_episode)},
          {"ego_deviation_m", JsonNumber(m.ego_deviation)},
          {"other_deviation_m", JsonNumber(m.other_deviation)},
          {"misdetection_pct", JsonNumber(m.misdetection)},
          {"misdetection_step_pct", Numbers(m.misdetection_step)},
          {"nav_time_s", JsonNumber(m.nav_time)},
          {"success_pct", JsonNumber(m.success)},
          {"episode_status", StatusCounts<EpisodeStatus>(m.status_count, kNumEpisodeStatus)}};
}

std::string Upper(std::string s) {
  for (char& c : s) c = static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
  return s;
}

}  // namespace

json JsonNumber(double v) { return std::isfinite(v) ? json(v) : json(nullptr); }

json SimulateJson(const BatchResult& r, int agents, const std::string& solver,
                  const std::string& predictor, const std::string& out) {
  const AggregateMetrics& m = r.metrics;
  const double wall = r.wall_time_s;
  return {{"output", out},
          {"episodes", m.episodes},
          {"episodes_simulated", r.episodes_done},
          {"agents", agents},
          {"solver", solver},
          {"predictor", predictor},
          {"threads", r.threads},
          {"collisions", m.collisions},
          {"collision_rate", m.CollisionRate()},
          {"agent_episodes", m.agent_episodes},
          {"agent_collisions", m.agent_collisions},
          {"agent_collision_rate", m.AgentCollisionRate()},
          {"successes", m.successes},
          {"success_rate", m.SuccessRate()},
          {"mean_ego_nav_time_s", JsonNumber(m.MeanEgoNavTime())},
          {"mean_ego_deviation_m", JsonNumber(m.MeanEgoDeviation())},
          {"mean_other_deviation_m", JsonNumber(m.MeanOtherDeviation())},
          {"solves", m.solves},
          {"solver_failures", m.solver_failures},
          {"predictions", m.predictions},
          {"predictor_failures", m.predictor_failures},
          {"solve_status", StatusCounts<SolveStatus>(m.solve_status_count, kNumSolveStatus)},
          {"episode_status", StatusCounts<EpisodeStatus>(m.status_count, kNumEpisodeStatus)},
          {"wall_time_s", wall},
          {"episodes_per_s", wall > 0 ? r.episodes_done / wall : 0.0},
          {"solves_per_s", wall > 0 ? m.solves / wall : 0.0},
          {"mean_solve_ms", m.solves ? 1e3 * m.solve_time_s / m.solves : 0.0}};
}

json DisplacementTableJson(const std::string& range, int64_t count,
                           const std::vector<PredictorRow>& rows) {
  json predictors = json::array();
  for (const PredictorRow& row : rows) {
    predictors.push_back({{"name", row.name},
                          {"ade_m", JsonNumber(row.e.ade)},
                          {"fde_m", JsonNumber(row.e.fde)},
                          {"windows", row.e.windows},
                          {"failed", row.e.failed}});
  }
  return {{"range", range}, {"episodes", count}, {"predictors", std::move(predictors)}};
}

json TrainJson(const LstmTrainResult& r, const std::string& model_file, json tables) {
  json epochs = json::array();
  for (const LstmEpochReport& e : r.epochs) {
    epochs.push_back({{"epoch", e.epoch},
                      {"train_loss_m2", JsonNumber(e.train_loss)},
                      {"validation_loss_m2", JsonNumber(e.validation_loss)},
                      {"improved", e.improved},
                      {"seconds", e.seconds},
                      {"windows_per_s", e.windows_per_second}});
  }
  json doc = {{"model", model_file},
              {"epochs", std::move(epochs)},
              {"stopped_early", r.stopped_early},
              {"best_epoch", r.best_epoch},
              {"best_validation_loss_m2", JsonNumber(r.best_validation_loss)},
              {"seconds", r.seconds},
              {"validation_episodes", r.validation_episodes.size()}};
  doc.update(tables);
  return doc;
}

json ReproduceJson(const ProtocolResult& r, const std::string& run_file) {
  const PaperTables* paper = PaperTablesFor(r.num_agents);
  json methods = json::array();
  for (const MethodResult& m : r.methods) {
    const std::string upper = Upper(m.name);
    json method_paper = nullptr;
    if (paper) {
      for (const PaperMethodRow& row : paper->comparison)
        if (row.method == upper) method_paper = PaperJson(row.metrics);
    }
    const std::vector<PaperIterationRow>* iterations = nullptr;
    const std::vector<PaperStepRow>* steps = nullptr;
    if (paper && (m.name == "icp" || m.name == "iscp")) {
      iterations = m.name == "icp" ? &paper->icp : &paper->iscp;
      steps = m.name == "icp" ? &paper->icp_steps : &paper->iscp_steps;
    }
    json rows = json::array();
    for (const IterationResult& row : m.rows) {
      json row_paper = nullptr, row_steps = nullptr;
      if (iterations) {
        for (const PaperIterationRow& p : *iterations)
          if (p.iteration == row.iteration) row_paper = PaperJson(p.metrics);
        for (const PaperStepRow& p : *steps)
          if (p.iteration == row.iteration)
            row_steps = {{"all_pct", JsonNumber(p.all_steps)}, {"step_pct", Numbers(p.step)}};
      }
      rows.push_back({{"iteration", row.iteration},
                      {"metrics", MetricsJson(row.metrics)},
                      {"paper", std::move(row_paper)},
                      {"paper_misdetection", std::move(row_steps)},
                      {"q_m", Matrix(row.q, r.num_agents, r.horizon)},
                      {"q_hat_m", Matrix(row.q_hat, r.num_agents, r.horizon)},
                      {"delta_q_m", JsonNumber(row.delta_q)},
                      {"w1_norm_m", JsonNumber(row.w1_norm)},
                      {"contraction", JsonNumber(row.contraction)},
                      {"K", row.rank.k},
                      {"v", row.rank.v},
                      {"p", row.rank.p},
                      {"eps_effective", JsonNumber(row.rank.epsilon_effective)},
                      {"test_set", row.test_set}});
    }
    methods.push_back({{"name", m.name},
                       {"in_paper", InPaper(m.name)},
                       {"gamma", m.gamma},
                       {"stop_iteration", m.stop_iteration >= 0 ? json(m.stop_iteration) : json(nullptr)},
                       {"final_iteration", m.final_iteration},
                       {"stop_iteration_qhat", m.stop_iteration_qhat >= 0 ? json(m.stop_iteration_qhat) : json(nullptr)},
                       {"stop_iteration_q", m.stop_iteration_q >= 0 ? json(m.stop_iteration_q) : json(nullptr)},
                       {"paper", std::move(method_paper)},
                       {"rows", std::move(rows)}});
  }
  return {{"run_file", run_file},
          {"agents", r.num_agents},
          {"horizon", r.horizon},
          {"collision_unit", r.num_agents > 2 ? "agent-episode" : "episode"},
          {"calibrated_agents", r.calibrated_agents},
          {"methods", std::move(methods)},
          {"episodes_simulated", r.episodes_simulated},
          {"training_time_s", r.training_time_s},
          {"wall_time_s", r.wall_time_s},
          {"units_resumed", r.units_resumed}};
}

}  // namespace endocp::cli
