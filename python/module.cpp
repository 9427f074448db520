// The endocp Python module (docs/python.md): simulate through the CLI's own command,
// stored scores as numpy arrays, conformal radii from scores, and the LSTM predictor.
// Every call releases the GIL while the engine works. C++ exceptions become Python ones
// with the same message: usage errors ValueError, file and I/O failures OSError, anything
// else RuntimeError (Translate below).
#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include "calibration/conformal.h"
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

// A Python value as command-line words after "--<key>": a number or string is one word,
// a list or tuple one word per item; True is the bare flag, False and None leave the
// option out (every endocp flag defaults to off).
void AppendOption(std::vector<std::string>& args, const std::string& key, const py::handle& value) {
  const bool word_chars = key.find_first_not_of("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ"
                                                "0123456789_-") == std::string::npos;
  if (key.empty() || key[0] == '-' || key[0] == '_' || !word_chars)
    throw py::value_error("simulate: option name '" + key + "' is not an option's long name "
                          "(letters, digits, '-' and '_', as 'q_agent' or 'q-agent')");
  std::string flag = "--" + key;
  for (char& c : flag)
    if (c == '_') c = '-';
  auto word = [&](const py::handle& v) -> std::string {
    if (py::isinstance<py::bool_>(v))
      throw py::value_error("simulate: " + flag + ": a list item cannot be True or False");
    if (py::isinstance<py::int_>(v)) return py::str(v);
    if (py::isinstance<py::float_>(v)) return py::repr(v);  // the shortest exact decimal
    if (IsPath(v)) return FsBytes(v);
    throw py::value_error("simulate: " + flag + ": expected a number, string, path, bool or list, got " +
                          std::string(py::str(py::type::of(v).attr("__name__"))));
  };
  if (value.is_none()) return;
  if (py::isinstance<py::bool_>(value)) {
    if (value.cast<bool>()) args.push_back(flag);
    return;
  }
  if (py::isinstance<py::list>(value) || py::isinstance<py::tuple>(value)) {
    const py::sequence items = py::reinterpret_borrow<py::sequence>(value);
    if (items.size() == 0) return;  // the default: an empty list
    args.push_back(flag);
    for (const py::handle& v : items) args.push_back(word(v));
    return;
  }
  args.push_back(flag);
  args.push_back(word(value));
}

py::object Simulate(const py::object& config, bool progress, const py::kwargs& options) {
  std::vector<std::string> args;
  py::dict merged;
  if (py::isinstance<py::dict>(config)) {
    merged = py::reinterpret_borrow<py::dict>(config);
  } else if (!config.is_none()) {
    if (!IsPath(config))
      throw py::value_error("simulate: config must be a dict of options or the path of a TOML "
                            "config file, got " +
                            std::string(py::str(py::type::of(config).attr("__name__"))));
    args = {"--config", FsBytes(config)};
  }
  args.push_back("simulate");
  for (const auto& [key, value] : merged) AppendOption(args, py::str(key), value);
  for (const auto& [key, value] : options) {
    if (merged.contains(key))
      throw py::value_error("simulate: option '" + std::string(py::str(key)) +
                            "' is given both in the dict and as a keyword");
    AppendOption(args, py::str(key), value);
  }
  // A "config" option is the main program's --config, read before the command's name (as
  // main() moves it there).
  const auto config_flag = std::find(args.begin(), args.end(), "--config");
  if (config_flag != args.end() && config_flag + 1 != args.end() &&
      config_flag != args.begin()) {
    const std::vector<std::string> pair(config_flag, config_flag + 2);
    args.erase(config_flag, config_flag + 2);
    args.insert(args.begin(), pair.begin(), pair.end());
  }
  if (!progress) args.push_back("--no-progress");

  // Ctrl-C stops the run only when Python's signal handlers run on this thread.
  const py::module_ threading = py::module_::import("threading");
  const bool main_thread = threading.attr("current_thread")().is(threading.attr("main_thread")());
  CliRun run;
  {
    py::gil_scoped_release release;
    run = RunSimulate(args, main_thread);
  }
  if (run.status == 130) {
    PyErr_SetString(PyExc_KeyboardInterrupt, ("endocp simulate: interrupted; nothing written to " +
                                              run.out).c_str());
    throw py::error_already_set();
  }
  if (run.status != 0)
    throw std::runtime_error("endocp simulate: exit status " + std::to_string(run.status));
  if (!run.ran) return py::none();
  return py::module_::import("os").attr("fsdecode")(py::bytes(run.out));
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
      "    path = endocp.simulate({'agents': 2, 'episodes': 200, 'q': 0.4, 'out': 'run.h5'})\n"
      "    u = endocp.scores(path)                  # (E, N, H)\n"
      "    cal = endocp.calibrate(u, eps=0.15, delta=0.01)\n"
      "    cal['q']                                 # (N, H) radii [m]\n\n"
      "Errors: ValueError for bad input (the endocp program's message, exit 2 there), "
      "OSError for unreadable, damaged or unwritable files (exit 1), KeyboardInterrupt "
      "after Ctrl-C stopped a simulate.";
  py::register_local_exception_translator(Translate);

  m.def("simulate", &Simulate, py::arg("config") = py::none(), py::kw_only(),
        py::arg("progress") = true,
        "simulate(config=None, *, progress=True, **options) -> str\n\n"
        "Runs `endocp simulate` in this process and returns the output file's path (--out, "
        "'simulate.h5' by default), or None when only --help or --print-config printed.\n"
        "config: a dict of the command's options by long name ({'agents': 2, 'episodes': "
        "100, 'out': 'x.h5'}; '-' or '_' in names), or the path of a TOML config file with a "
        "[simulate] section (endocp --config). Keyword options are added to either; they "
        "win over the file, as the command line does. Values: numbers and strings as "
        "written, lists for options that take several values (q=[0.1, 0.2, ...]), True for "
        "a flag; False and None leave an option out.\n"
        "progress=False passes --no-progress. The program's tables and notes go to this "
        "process's stdout/stderr (file descriptors 1 and 2). Ctrl-C (SIGINT on the main "
        "thread) stops after the episodes in flight, writes nothing and raises "
        "KeyboardInterrupt; the completed checkpoints stay in <out>.parts/ for resume=True.");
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
