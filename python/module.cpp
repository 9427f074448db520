// The endocp Python module (docs/python.md): simulate through the CLI's own command,
// stored scores as numpy arrays, conformal radii from scores, and the LSTM predictor.
// Every call releases the GIL while the engine works. C++ exceptions become Python ones
// with the same message: usage errors ValueError, file and I/O failures OSError, anything
// else RuntimeError (Translate below).
#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <limits>
#include <memory>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include "calibration/conformal.h"
#include "common/atomic_file.h"
#include "engine/calibration_reduce.h"
#include "engine/episode_set_reader.h"
#include "predictors/lstm_model.h"
#include "predictors/lstm_predictor.h"
#include "python/cli_runner.h"
#include "solvers/mpc_problem.h"
#include "tools/endocp/commands.h"

namespace py = pybind11;

namespace endocp::python {
namespace {

using DoubleArray = py::array_t<double, py::array::c_style | py::array::forcecast>;

// The exception mapping of the whole module (docs/python.md, "Errors"): the classes main()
// exits 2 for become ValueError; the failures it exits 1 for become OSError when they are
// std::runtime_error (unreadable, damaged or unwritable files: every runtime_error the
// engine and readers throw names a file), RuntimeError otherwise.
void Translate(std::exception_ptr p) {
  try {
    if (p) std::rethrow_exception(p);
  } catch (const py::builtin_exception&) {
    throw;  // pybind11's own (py::value_error, ...): its default translator
  } catch (const py::error_already_set&) {
    throw;
  } catch (const CLI::ParseError& e) {
    PyErr_SetString(PyExc_ValueError, e.what());
  } catch (const endocp::cli::UsageError& e) {
    PyErr_SetString(PyExc_ValueError, e.what());
  } catch (const endocp::InputFileError& e) {
    PyErr_SetString(e.error == ENOENT   ? PyExc_FileNotFoundError
                    : e.error == EISDIR ? PyExc_IsADirectoryError
                    : e.error == EACCES ? PyExc_PermissionError
                                        : PyExc_OSError,
                    e.what());
  } catch (const std::invalid_argument& e) {
    PyErr_SetString(PyExc_ValueError, e.what());
  } catch (const std::out_of_range& e) {
    PyErr_SetString(PyExc_IndexError, e.what());
  } catch (const std::runtime_error& e) {
    PyErr_SetString(PyExc_OSError, e.what());
  }
}

// A str, bytes or os.PathLike as the bytes the program would get in argv: os.fsencode, so
// a file name that is not UTF-8 (str with surrogate escapes, or bytes) keeps its bytes.
std::string FsBytes(const py::handle& v) {
  return py::bytes(py::module_::import("os").attr("fsencode")(v));
}

bool IsPath(const py::handle& v) {
  return py::isinstance<py::str>(v) || py::isinstance<py::bytes>(v) || py::hasattr(v, "__fspath__");
}

// A Python value as the words its option takes (ConfigFileReader::SetValue): a number or
// string is one word, a list or tuple one word per item; True and False are a flag's
// "true" and "false"; None leaves the option out (its default).
std::optional<std::vector<std::string>> OptionWords(const std::string& command,
                                                    const std::string& key,
                                                    const py::handle& value) {
  auto word = [&](const py::handle& v) -> std::string {
    if (py::isinstance<py::bool_>(v))
      throw py::value_error(command + ": " + key + ": a list item cannot be True or False");
    if (py::isinstance<py::int_>(v)) return py::str(v);
    if (py::isinstance<py::float_>(v)) return py::repr(v);  // the shortest exact decimal
    if (IsPath(v)) return FsBytes(v);
    throw py::value_error(command + ": " + key + ": expected a number, string, path, bool or list, got " +
                          std::string(py::str(py::type::of(v).attr("__name__"))));
  };
  if (value.is_none()) return std::nullopt;
  if (py::isinstance<py::bool_>(value)) return std::vector<std::string>{value.cast<bool>() ? "true" : "false"};
  std::vector<std::string> words;
  if (py::isinstance<py::list>(value) || py::isinstance<py::tuple>(value)) {
    for (const py::handle& v : py::reinterpret_borrow<py::sequence>(value)) words.push_back(word(v));
    return words;
  }
  words.push_back(word(value));
  return words;
}

// An option's key as the command names it: "q_agent" and "q-agent" are --q-agent.
std::string OptionKey(const std::string& command, const py::handle& name) {
  std::string key = py::str(name);
  const bool word_chars = key.find_first_not_of("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ"
                                                "0123456789_-") == std::string::npos;
  if (key.empty() || key[0] == '-' || key[0] == '_' || !word_chars)
    throw py::value_error(command + ": option name '" + key + "' is not an option's long name "
                          "(letters, digits, '-' and '_', as 'q_agent' or 'q-agent')");
  for (char& c : key)
    if (c == '_') c = '-';
  return key;
}

// simulate, train and reproduce: the program's command run in this process with the
// options of `config` (a dict, or a TOML file's path) and `options`, returning its --json
// document as a dict (docs/json.md); None when it only printed (print_config=True).
py::object Command(const std::string& command, const py::object& config, bool progress,
                   const py::kwargs& options) {
  CommandCall call;
  call.command = command;
  py::dict merged;
  if (py::isinstance<py::dict>(config)) {
    merged = py::reinterpret_borrow<py::dict>(config);
  } else if (!config.is_none()) {
    if (!IsPath(config))
      throw py::value_error(command + ": config must be a dict of options or the path of a TOML "
                            "config file, got " +
                            std::string(py::str(py::type::of(config).attr("__name__"))));
    call.config_file = FsBytes(config);
  }
  for (const auto& [key, value] : options) {
    if (merged.contains(key))
      throw py::value_error(command + ": option '" + std::string(py::str(key)) +
                            "' is given both in the dict and as a keyword");
  }
  for (const py::dict& d : {merged, py::dict(options)}) {
    for (const auto& [name, value] : d) {
      const std::string key = OptionKey(command, name);
      if (key == "config") {  // the program's --config, after the command's name too
        call.config_file = FsBytes(value);
        continue;
      }
      const std::optional<std::vector<std::string>> words = OptionWords(command, key, value);
      if (words) call.options.emplace_back(key, *words);
    }
  }
  if (!progress) call.options.emplace_back("no-progress", std::vector<std::string>{"true"});

  // Ctrl-C stops the run only when Python's signal handlers run on this thread.
  const py::module_ threading = py::module_::import("threading");
  call.cancel_on_sigint = threading.attr("current_thread")().is(threading.attr("main_thread")());
  CommandRun run;
  {
    py::gil_scoped_release release;
    run = RunCommand(call);
  }
  if (run.status == 130) {
    PyErr_SetString(PyExc_KeyboardInterrupt,
                    ("endocp " + command + ": interrupted; nothing written").c_str());
    throw py::error_already_set();
  }
  if (run.status != 0)
    throw std::runtime_error("endocp " + command + ": exit status " + std::to_string(run.status));
  if (run.document.is_null()) return py::none();
  const std::string text =
      run.document.dump(-1, ' ', false, nlohmann::ordered_json::error_handler_t::replace);
  py::object doc = py::module_::import("json").attr("loads")(text);
  // The file written, as os.fsdecode gives it: JSON cannot hold a path's bytes that are
  // not UTF-8.
  const char* key = command == "simulate" ? "output" : command == "train" ? "model" : "run_file";
  doc[key] = py::module_::import("os").attr("fsdecode")(py::bytes(run.out));
  return doc;
}

py::array_t<double> Scores(const py::object& file, const std::string& group) {
  const std::string path = FsBytes(file);
  std::vector<double> scores;  // (E, N, H)
  EpisodeSetSummary summary;
  {
    py::gil_scoped_release release;
    const std::unique_ptr<EpisodeSetReader> reader = EpisodeSetReader::Open(path, group);
    summary = reader->summary();
    const size_t cell = static_cast<size_t>(summary.num_agents) * summary.horizon;
    scores.resize(static_cast<size_t>(summary.num_episodes) * cell);
    EpisodeRecord rec;
    for (int64_t e = 0; e < summary.num_episodes; ++e) {
      reader->ReadEpisode(e, rec);
      std::memcpy(scores.data() + e * cell, rec.scores.data(), cell * sizeof(double));
    }
  }
  py::array_t<double> out({static_cast<py::ssize_t>(summary.num_episodes),
                           static_cast<py::ssize_t>(summary.num_agents),
                           static_cast<py::ssize_t>(summary.horizon)});
  std::memcpy(out.mutable_data(), scores.data(), scores.size() * sizeof(double));
  return out;
}

// Every dataset of an episode set, read and checked by endocp's reader, as numpy arrays
// of the file's shapes (docs/file_format.md): the per-step ones over all episodes' rows,
// the per-episode ones over episodes, and episode_offset; plus the set's description.
struct SetArrays {
  EpisodeSetSummary summary;
  EpisodeSetInfo info;
  std::vector<int64_t> offset;  // (E + 1)
  // per step: (S, ...); per episode: (E, ...)
  std::vector<double> state, control, prediction, slack, nav_time, deviation, scores, start, goal,
      min_distance, mean_radius;
  std::vector<int8_t> solve_status, collided, reached_goal, success, status, missed;
  std::vector<int16_t> solve_iterations;
  std::vector<int32_t> solver_failures, predictor_failures, solves, observed_errors, missed_errors;
  std::vector<int64_t> episode_index;
};

template <class T>
void AppendRows(std::vector<T>& out, const std::vector<T>& in, size_t count) {
  out.insert(out.end(), in.begin(), in.begin() + static_cast<std::ptrdiff_t>(count));
}

SetArrays ReadSetArrays(const std::string& path, const std::string& group) {
  const std::unique_ptr<EpisodeSetReader> reader = EpisodeSetReader::Open(path, group);
  SetArrays a;
  a.summary = reader->summary();
  a.info = reader->info();
  const size_t n = static_cast<size_t>(a.summary.num_agents), h = static_cast<size_t>(a.summary.horizon);
  a.offset.push_back(0);
  EpisodeRecord r;
  for (int64_t e = 0; e < a.summary.num_episodes; ++e) {
    reader->ReadEpisode(e, r);
    const size_t rows = static_cast<size_t>(r.num_rows);
    a.offset.push_back(a.offset.back() + r.num_rows);
    AppendRows(a.state, r.state, rows * n * 4);
    AppendRows(a.control, r.control, rows * n * 2);
    AppendRows(a.prediction, r.prediction, rows * n * h * 2);
    AppendRows(a.solve_status, r.solve_status, rows * n);
    AppendRows(a.solve_iterations, r.solve_iterations, rows * n);
    AppendRows(a.slack, r.slack, rows * n);
    AppendRows(a.collided, r.collided, n);
    AppendRows(a.reached_goal, r.reached_goal, n);
    AppendRows(a.nav_time, r.nav_time, n);
    AppendRows(a.deviation, r.deviation, n);
    AppendRows(a.solver_failures, r.solver_failures, n);
    AppendRows(a.predictor_failures, r.predictor_failures, n);
    AppendRows(a.solves, r.solves, n);
    AppendRows(a.scores, r.scores, n * h);
    AppendRows(a.start, r.start, n * 2);
    AppendRows(a.goal, r.goal, n * 2);
    a.success.push_back(r.success);
    a.status.push_back(static_cast<int8_t>(r.status));
    a.min_distance.push_back(r.min_distance);
    a.episode_index.push_back(r.episode_index);
    if (a.info.aci) {
      AppendRows(a.missed, r.missed, n * h);
      AppendRows(a.observed_errors, r.observed_errors, n * h);
      AppendRows(a.missed_errors, r.missed_errors, n * h);
      AppendRows(a.mean_radius, r.mean_radius, n * h);
    }
  }
  return a;
}

template <class T>
py::array_t<T> Array(const std::vector<T>& values, std::vector<py::ssize_t> shape) {
  py::array_t<T> out(shape);
  if (!values.empty()) std::memcpy(out.mutable_data(), values.data(), values.size() * sizeof(T));
  return out;
}

// read_set: a dict of numpy arrays (as_xarray=False) or an xarray Dataset with the file's
// dimension names.
py::object ReadSet(const py::object& file, const std::string& group, bool as_xarray) {
  const std::string path = FsBytes(file);
  SetArrays a;
  {
    py::gil_scoped_release release;
    a = ReadSetArrays(path, group);
  }
  const py::ssize_t s = static_cast<py::ssize_t>(a.summary.num_rows);
  const py::ssize_t e = static_cast<py::ssize_t>(a.summary.num_episodes);
  const py::ssize_t n = a.summary.num_agents, h = a.summary.horizon;
  // name -> (array, dimension names)
  std::vector<std::pair<std::string, std::pair<py::object, std::vector<std::string>>>> vars = {
      {"state", {Array(a.state, {s, n, 4}), {"row", "agent", "state_component"}}},
      {"control", {Array(a.control, {s, n, 2}), {"row", "agent", "control_component"}}},
      {"prediction", {Array(a.prediction, {s, n, h, 2}), {"row", "agent", "step", "position_component"}}},
      {"solve_status", {Array(a.solve_status, {s, n}), {"row", "agent"}}},
      {"solve_iterations", {Array(a.solve_iterations, {s, n}), {"row", "agent"}}},
      {"slack", {Array(a.slack, {s, n}), {"row", "agent"}}},
      {"episode_offset", {Array(a.offset, {e + 1}), {"episode_boundary"}}},
      {"episode_index", {Array(a.episode_index, {e}), {"episode"}}},
      {"status", {Array(a.status, {e}), {"episode"}}},
      {"success", {Array(a.success, {e}), {"episode"}}},
      {"collided", {Array(a.collided, {e, n}), {"episode", "agent"}}},
      {"reached_goal", {Array(a.reached_goal, {e, n}), {"episode", "agent"}}},
      {"nav_time", {Array(a.nav_time, {e, n}), {"episode", "agent"}}},
      {"deviation", {Array(a.deviation, {e, n}), {"episode", "agent"}}},
      {"solver_failures", {Array(a.solver_failures, {e, n}), {"episode", "agent"}}},
      {"predictor_failures", {Array(a.predictor_failures, {e, n}), {"episode", "agent"}}},
      {"solves", {Array(a.solves, {e, n}), {"episode", "agent"}}},
      {"scores", {Array(a.scores, {e, n, h}), {"episode", "agent", "step"}}},
      {"start", {Array(a.start, {e, n, 2}), {"episode", "agent", "position_component"}}},
      {"goal", {Array(a.goal, {e, n, 2}), {"episode", "agent", "position_component"}}},
      {"min_distance", {Array(a.min_distance, {e}), {"episode"}}},
      {"q", {Array(a.info.q, {n, h}), {"agent", "step"}}},
      {"uses_cp", {Array(a.info.uses_cp, {n}), {"agent"}}},
  };
  if (a.info.aci) {
    vars.push_back({"aci_missed", {Array(a.missed, {e, n, h}), {"episode", "agent", "step"}}});
    vars.push_back({"aci_observed_errors", {Array(a.observed_errors, {e, n, h}), {"episode", "agent", "step"}}});
    vars.push_back({"aci_missed_errors", {Array(a.missed_errors, {e, n, h}), {"episode", "agent", "step"}}});
    vars.push_back({"aci_mean_radius", {Array(a.mean_radius, {e, n, h}), {"episode", "agent", "step"}}});
  }
  py::dict attrs;
  attrs["dt"] = a.info.dt;
  attrs["num_agents"] = a.summary.num_agents;
  attrs["horizon"] = a.summary.horizon;
  attrs["description"] = a.info.description;
  attrs["file"] = py::module_::import("os").attr("fsdecode")(py::bytes(path));
  attrs["group"] = group;
  if (!as_xarray) {
    py::dict out;
    for (const auto& [name, v] : vars) out[py::str(name)] = v.first;
    out["attrs"] = attrs;
    return out;
  }
  const py::module_ xr = py::module_::import("xarray");
  py::dict data_vars;
  for (const auto& [name, v] : vars) data_vars[py::str(name)] = py::make_tuple(py::cast(v.second), v.first);
  py::dict coords;
  std::vector<int64_t> steps(static_cast<size_t>(h)), agents(static_cast<size_t>(n));
  for (py::ssize_t k = 0; k < h; ++k) steps[static_cast<size_t>(k)] = k + 1;
  for (py::ssize_t i = 0; i < n; ++i) agents[static_cast<size_t>(i)] = i;
  coords["step"] = py::cast(steps);
  coords["agent"] = py::cast(agents);
  coords["state_component"] = py::cast(std::vector<std::string>{"x", "y", "theta", "v"});
  coords["control_component"] = py::cast(std::vector<std::string>{"steering", "acceleration"});
  coords["position_component"] = py::cast(std::vector<std::string>{"x", "y"});
  return xr.attr("Dataset")(data_vars, py::arg("coords") = coords, py::arg("attrs") = attrs);
}

// episodes_table: one row per (episode, agent) with the per-episode columns, for pandas.
py::object EpisodesTable(const py::object& file, const std::string& group) {
  const std::string path = FsBytes(file);
  SetArrays a;
  {
    py::gil_scoped_release release;
    a = ReadSetArrays(path, group);
  }
  const size_t e = static_cast<size_t>(a.summary.num_episodes), n = static_cast<size_t>(a.summary.num_agents);
  std::vector<int64_t> episode(e * n), agent(e * n);
  std::vector<int8_t> status(e * n), success(e * n), uses_cp(e * n);
  std::vector<double> min_distance(e * n);
  for (size_t i = 0; i < e; ++i) {
    for (size_t j = 0; j < n; ++j) {
      episode[i * n + j] = a.episode_index[i];
      agent[i * n + j] = static_cast<int64_t>(j);
      status[i * n + j] = a.status[i];
      success[i * n + j] = a.success[i];
      min_distance[i * n + j] = a.min_distance[i];
      uses_cp[i * n + j] = a.info.uses_cp[j];
    }
  }
  const py::ssize_t rows = static_cast<py::ssize_t>(e * n);
  py::dict columns;
  columns["episode"] = Array(episode, {rows});
  columns["agent"] = Array(agent, {rows});
  columns["uses_cp"] = Array(uses_cp, {rows});
  py::list names;
  for (int st = 0; st < kNumEpisodeStatus; ++st) names.append(ToString(static_cast<EpisodeStatus>(st)));
  columns["status"] = py::module_::import("numpy").attr("asarray")(names)[Array(status, {rows})];
  columns["success"] = Array(success, {rows});
  columns["collided"] = Array(a.collided, {rows});
  columns["reached_goal"] = Array(a.reached_goal, {rows});
  columns["nav_time_s"] = Array(a.nav_time, {rows});
  columns["deviation_m"] = Array(a.deviation, {rows});
  columns["solves"] = Array(a.solves, {rows});
  columns["solver_failures"] = Array(a.solver_failures, {rows});
  columns["predictor_failures"] = Array(a.predictor_failures, {rows});
  columns["min_distance_m"] = Array(min_distance, {rows});
  return py::module_::import("pandas").attr("DataFrame")(columns);
}

// The keys of `endocp calibrate --json` (docs/json.md), q as an (N, H) array with inf
// where the JSON has null, and "in" and "group" empty: the scores came from memory.
py::dict Calibrate(const DoubleArray& scores, double eps, double delta, const std::string& score,
                   const std::string& rank) {
  if (scores.ndim() != 3)
    throw py::value_error("calibrate: scores must have shape (K, N, H), got " +
                          std::to_string(scores.ndim()) + " dimensions");
  const py::ssize_t k = scores.shape(0), n = scores.shape(1), h = scores.shape(2);
  if (n < 1 || h < 1)
    throw py::value_error("calibrate: scores must have N >= 1 agents and H >= 1 steps");
  const double* data = scores.data();
  const size_t size = static_cast<size_t>(k * n * h);
  for (size_t i = 0; i < size; ++i)
    if (!std::isfinite(data[i]))
      throw py::value_error("calibrate: scores[" + std::to_string(i / (n * h)) + ", " +
                            std::to_string(i / h % n) + ", " + std::to_string(i % h) +
                            "] is not finite");
  const ScoreMode mode = ParseScoreMode(score);
  ConformalSettings settings;
  settings.epsilon = eps;
  settings.delta = delta;
  if (rank == ToString(RankRule::kPac)) {
    settings.rank = RankRule::kPac;
  } else if (rank == ToString(RankRule::kMarginal)) {
    settings.rank = RankRule::kMarginal;
  } else {
    throw py::value_error("rank: expected 'pac' or 'marginal', got '" + rank + "'");
  }
  try {
    settings.Validate();
  } catch (const InvalidSetting& e) {  // named as the parameter, as the CLI names --eps
    throw py::value_error(std::string(e.field() == &settings.epsilon ? "eps" : "delta") + ": " +
                          e.problem());
  }
  CalibrationResult r;
  {
    py::gil_scoped_release release;
    r = CalibrateScores(std::vector<double>(data, data + size), static_cast<int>(n),
                        static_cast<int>(h), settings, mode);
  }
  py::array_t<double> q({n, h});
  std::memcpy(q.mutable_data(), r.q.data(), r.q.size() * sizeof(double));
  py::dict d;
  d["K"] = r.rank.k;
  d["v"] = r.rank.v;
  d["p"] = r.rank.p;
  d["eps_effective"] = r.rank.epsilon_effective;
  d["too_small"] = r.rank.too_small();
  d["smallest_k"] = SmallestCalibrationSet(settings);
  d["q"] = q;
  d["in"] = py::list();
  d["group"] = py::none();
  d["agents"] = r.num_agents;
  d["horizon"] = r.horizon;
  d["eps"] = eps;
  d["delta"] = delta;
  d["rank"] = ToString(settings.rank);
  d["score"] = ToString(mode);
  return d;
}

// A loaded LSTM model; predict runs a fresh predictor over a whole history.
class Predictor {
 public:
  explicit Predictor(const std::string& path) : path_(path) {
    py::gil_scoped_release release;
    model_ = LoadLstmModel(path);
  }

  // history (T, N, 4) joint states (x, y, θ, v) at t = 0..T−1 → (T, N, H, 2): row t is
  // every agent's Ŷ_{t+1..t+H|t} after observing rows 0..t, as simulate stores it; NaN
  // where the predictor's output is not finite (simulate stores "stays where it is").
  py::array_t<double> Predict(const DoubleArray& history, int horizon) const {
    if (history.ndim() != 3 || history.shape(2) != 4)
      throw py::value_error("predict: history must have shape (T, N, 4): (x, y, theta, v) of N "
                            "agents at T steps");
    const py::ssize_t steps = history.shape(0), n = history.shape(1);
    if (steps < 1) throw py::value_error("predict: history has no step (T = 0)");
    if (n < 1 || n > kMaxPredictedAgents)
      throw py::value_error("predict: N = " + std::to_string(n) + " agents, expected 1.." +
                            std::to_string(kMaxPredictedAgents));
    if (horizon < 1 || horizon > kMaxPredictionHorizon)
      throw py::value_error("predict: horizon = " + std::to_string(horizon) + ", expected 1.." +
                            std::to_string(kMaxPredictionHorizon));
    const double* in = history.data();
    for (py::ssize_t i = 0; i < steps * n * 4; ++i)
      if (!std::isfinite(in[i]))
        throw py::value_error("predict: history[" + std::to_string(i / (n * 4)) + ", " +
                              std::to_string(i / 4 % n) + ", " + std::to_string(i % 4) +
                              "] is not finite");
    py::array_t<double> out({steps, n, static_cast<py::ssize_t>(horizon), py::ssize_t{2}});
    double* o = out.mutable_data();
    {
      py::gil_scoped_release release;
      LstmPredictor predictor(model_);
      predictor.Reset(static_cast<int>(n), horizon);
      JointState joint(n, 4);
      PredictedTrack track;
      for (py::ssize_t t = 0; t < steps; ++t) {
        for (py::ssize_t i = 0; i < n; ++i)
          for (int c = 0; c < 4; ++c) joint(i, c) = in[(t * n + i) * 4 + c];
        predictor.Observe(joint);
        for (py::ssize_t j = 0; j < n; ++j) {
          const bool finite = predictor.Predict(static_cast<int>(j), track);
          double* row = o + ((t * n + j) * horizon) * 2;
          for (int k = 0; k < horizon; ++k) {
            row[2 * k] = finite ? track(0, k) : std::numeric_limits<double>::quiet_NaN();
            row[2 * k + 1] = finite ? track(1, k) : std::numeric_limits<double>::quiet_NaN();
          }
        }
      }
    }
    return out;
  }

  const LstmConfig& config() const { return model_->config(); }
  const std::string& path() const { return path_; }

 private:
  std::string path_;
  std::shared_ptr<const LstmModel> model_;
};

}  // namespace
}  // namespace endocp::python

PYBIND11_MODULE(endocp, m) {
  using namespace endocp::python;
  m.doc() =
      "endocp: batches of interactive multi-agent MPC episodes with conformal prediction "
      "(docs/python.md).\n\n"
      "    run = endocp.simulate({'agents': 2, 'episodes': 200, 'q': 0.4, 'out': 'run.h5'})\n"
      "    u = endocp.scores(run['output'])         # (E, N, H)\n"
      "    cal = endocp.calibrate(u, eps=0.15, delta=0.01)\n"
      "    cal['q']                                 # (N, H) radii [m]\n\n"
      "Errors: ValueError for bad input (the endocp program's message, exit 2 there), "
      "OSError for unreadable, damaged or unwritable files (exit 1), KeyboardInterrupt "
      "after Ctrl-C stopped a simulate.";
  py::register_local_exception_translator(Translate);
  // numpy is what every array comes back as: without it, say which interpreter the module
  // was built for rather than fail later with a bare "No module named 'numpy'".
  try {
    py::module_::import("numpy");
  } catch (const py::error_already_set&) {
    const std::string running = py::str(py::module_::import("sys").attr("executable"));
    throw py::import_error("endocp: numpy cannot be imported by this Python (" + running +
                           "); the module was built for " ENDOCP_PYTHON_EXECUTABLE
                           ", whose numpy (Debian's python3-numpy) it uses: run it with "
                           ENDOCP_PYTHON_EXECUTABLE);
  }

  const char* kCommandDoc =
      "(config=None, *, progress=True, **options) -> dict | None\n\n"
      "Runs the endocp command of that name in this process, with the program's options, "
      "defaults, checks, messages and files, and returns its --json document as a dict "
      "(docs/json.md; simulate's 'output' is the file written), or None when it only printed "
      "(print_config=True).\n"
      "config: a dict of the command's options by long name ({'agents': 2, 'episodes': 100, "
      "'out': 'x.h5'}; '-' or '_' in names), or the path of a TOML config file with a section "
      "of the command's name (endocp --config). Keyword options are added to either; they "
      "win over the file, as the command line does. Values: numbers and strings as written, "
      "lists for options that take several values (q=[0.1, 0.2, ...]), True/False for a "
      "flag; None leaves an option out.\n"
      "The tables for people are not printed (the dict holds them); progress=False passes "
      "--no-progress. Ctrl-C (SIGINT on the main thread) stops after the work in flight, "
      "writes nothing and raises KeyboardInterrupt; the completed units stay in <out>.parts/ "
      "for resume=True.";
  for (const char* command : {"simulate", "train", "reproduce"}) {
    const std::string name = command;
    m.def(
        command,
        [name](const py::object& config, bool progress, const py::kwargs& options) {
          return Command(name, config, progress, options);
        },
        py::arg("config") = py::none(), py::kw_only(), py::arg("progress") = true,
        (name + kCommandDoc).c_str());
  }
  m.def("read_set", &ReadSet, py::arg("file"), py::arg("group") = "/", py::kw_only(),
        py::arg("as_xarray") = false,
        "read_set(file, group='/', *, as_xarray=False) -> dict | xarray.Dataset\n\n"
        "Every dataset of an episode set (group '/' of a simulate file, e.g. "
        "'/sets/icp/iter_1/test' of a run file), read and checked by endocp's reader: a dict "
        "of numpy arrays of the file's shapes (per-step datasets over all rows, per-episode "
        "ones over episodes, episode_offset, q, uses_cp) and 'attrs' (dt, num_agents, "
        "horizon, description); with as_xarray=True an xarray Dataset with the file's "
        "dimension names.");
  m.def("episodes_table", &EpisodesTable, py::arg("file"), py::arg("group") = "/",
        "episodes_table(file, group='/') -> pandas.DataFrame\n\n"
        "One row per (episode, agent): episode, agent, uses_cp, status (its name), success, "
        "collided, reached_goal, nav_time_s, deviation_m, solves, solver_failures, "
        "predictor_failures, min_distance_m; the tidy table pandas, seaborn and R take.");
  m.def("scores", &Scores, py::arg("file"), py::arg("group") = "/",
        "scores(file, group='/') -> numpy.ndarray (E, N, H)\n\n"
        "The nonconformity scores U[e, j, k-1] = max_t |Y_{t+k,j} - Yhat_{t+k|t,j}| [m] of "
        "every episode e and predicted agent j at step k stored in an episode-set file "
        "(the `scores` dataset, docs/file_format.md), read and checked by endocp's reader.");
  m.def("calibrate", &Calibrate, py::arg("scores"), py::arg("eps"), py::arg("delta"),
        py::kw_only(), py::arg("score") = "per-agent", py::arg("rank") = "pac",
        "calibrate(scores, eps, delta, *, score='per-agent', rank='pac') -> dict\n\n"
        "Conformal radii from scores (K, N, H), as `endocp calibrate --json`: the same keys "
        "(K, v, p, eps_effective, too_small, q, in, group, agents, horizon, eps, delta, "
        "score), with q an (N, H) array holding inf where the JSON holds null, 'in' empty "
        "and 'group' None. p = K + 1 - v with v the largest integer such that "
        "Beta^-1_{K+1-v,v}(delta) >= 1 - eps (rank='pac', the calibrate command's default); "
        "rank='marginal' takes p = ceil((K+1)(1-eps)) and ignores delta (the paper's q-hat "
        "equation); score='joint' takes max over agents first.");

  py::class_<Predictor>(m, "Predictor",
                        "An LSTM trajectory predictor loaded from a model file of `endocp train`.")
      .def("predict", &Predictor::Predict, py::arg("history"),
           py::arg("horizon") = endocp::MpcSettings{}.horizon,
           "predict(history, horizon=10) -> numpy.ndarray (T, N, horizon, 2)\n\n"
           "history: (T, N, 4) joint states (x [m], y [m], theta [rad], v [m/s]) of N agents "
           "at steps t = 0..T-1 of one episode (a simulate file's `state` rows of an "
           "episode). Row t of the result is every agent's predicted positions at t+1..t+H "
           "after observing rows 0..t: what simulate stores as `prediction` at row t. NaN "
           "where the network's output is not finite.")
      .def_property_readonly("path", [](const Predictor& p) {
        return py::module_::import("os").attr("fsdecode")(py::bytes(p.path()));
      })
      .def_property_readonly("layers", [](const Predictor& p) { return p.config().num_layers; })
      .def_property_readonly("hidden", [](const Predictor& p) { return p.config().hidden; })
      .def_property_readonly("neighbours", [](const Predictor& p) { return p.config().neighbours; })
      .def_property_readonly("dt", [](const Predictor& p) { return p.config().dt; });
  m.def("load_predictor", [](const py::object& file) { return Predictor(FsBytes(file)); },
        py::arg("file"),
        "load_predictor(file) -> Predictor\n\nLoads and checks an LSTM model file.");
  m.attr("__version__") = endocp::cli::CodeVersion();
}
