// endocp plot: figures of a simulate file (also a shard or a merged file) or a reproduce
// run file. This side checks the options and that the file is an HDF5 file, finds the
// plot tool (share/endocp/report/endocp_plot.py beside the binary) and a Python that can
// run it, and runs it; the tool reads and checks the file's contents and draws.
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include <fmt/format.h>

#include "common/atomic_file.h"

#include "tools/endocp/console.h"
#include "tools/endocp/commands.h"
#include "tools/endocp/output_mode.h"
#include "tools/endocp/report_tool.h"
#include "tools/endocp/validators.h"

namespace endocp::cli {
namespace {

struct PlotOptions {
  std::string file;
  std::string out;                 // empty = <file without .h5>_plots
  std::string episodes;            // "A:B" or "A:"; empty = the first two of each set
  std::string steps = "auto";      // rows t whose predictions are drawn
  std::vector<std::string> sets;   // run files: groups under /sets, or "all"
  int64_t animate = -1;            // episode of the animation; -1 = the first chosen
  std::string animation = "auto";  // auto, gif, mp4 or none
  int dpi = 120;                   // resolution of the PNGs [dots per inch]
  std::string python;              // empty = $ENDOCP_PYTHON, else python3 on PATH
  OutputSettings output;
};

// HDF5's superblock signature; it sits at byte 0, 512, 1024, 2048, ... of the file.
constexpr char kHdf5Signature[] = "\x89HDF\r\n\x1a\n";

// FILE must be a readable regular file that carries the HDF5 signature.
void CheckFile(const std::string& path) {
  struct stat st {};
  if (stat(path.c_str(), &st) != 0)
    throw UsageError(fmt::format("FILE '{}': {}", path, std::strerror(errno)));
  if (!S_ISREG(st.st_mode)) throw UsageError(fmt::format("FILE '{}': not a regular file", path));
  std::ifstream in(path, std::ios::binary);
  if (!in) throw UsageError(fmt::format("FILE '{}': cannot be read: {}", path, std::strerror(errno)));
  for (std::streamoff at = 0; at + 8 <= static_cast<std::streamoff>(st.st_size);
       at = at == 0 ? 512 : 2 * at) {
    char head[8];
    in.seekg(at);
    if (!in.read(head, sizeof head)) break;
    if (std::memcmp(head, kHdf5Signature, sizeof head) == 0) return;
  }
  throw UsageError(fmt::format("FILE '{}': not an HDF5 file (no HDF5 signature); endocp plot "
                               "draws files written by endocp simulate, merge and reproduce",
                               path));
}

// "auto", or rows t >= 0 separated by commas.
void CheckSteps(const std::string& text) {
  if (text == "auto") return;
  std::stringstream in(text);
  std::string item;
  bool any = false;
  while (std::getline(in, item, ',')) {
    if (item.empty() || item.find_first_not_of("0123456789") != std::string::npos ||
        item.size() > 9)
      throw UsageError(fmt::format("--steps '{}': expected 'auto' or rows t >= 0 separated by "
                                   "commas, e.g. 0,20,40", text));
    any = true;
  }
  if (!any) throw UsageError(fmt::format("--steps '{}': expected 'auto' or rows t >= 0", text));
}

// The output directory, created if needed (`created` says so); not writable is a usage error
// naming --out.
std::string PrepareOut(const PlotOptions& o, bool& created) {
  std::string dir = o.out;
  if (dir.empty()) {
    dir = o.file;
    if (dir.size() > 3 && dir.compare(dir.size() - 3, 3, ".h5") == 0) dir.resize(dir.size() - 3);
    dir += "_plots";
  }
  std::error_code ec;
  created = std::filesystem::create_directories(dir, ec);
  if (ec || !std::filesystem::is_directory(dir))
    throw UsageError(fmt::format("--out '{}': cannot create the directory: {}", dir,
                                 ec ? ec.message() : "a file of that name exists"));
  if (access(dir.c_str(), W_OK) != 0)
    throw UsageError(fmt::format("--out '{}': not writable: {}", dir, std::strerror(errno)));
  return dir;
}

const char kHelp[] =
    "Draw PNG figures of an endocp file: a simulate file (also a shard written with\n"
    "--episode-range, or a file of endocp merge) or a run file of endocp reproduce.\n"
    "  trajectories_ep<e>.png  paths of the chosen episodes; at the chosen steps t the\n"
    "                          predictions made at t and, around each other agent's predicted\n"
    "                          position at step k, a circle of radius d_safe + q[j,k] (the\n"
    "                          ego's tightened MPC constraint; d_safe from the stored config,\n"
    "                          q alone when the file has none); run files: one panel per set\n"
    "  animation_ep<e>.gif     one episode in motion (GIF with Pillow, MP4 with ffmpeg on PATH;\n"
    "                          skipped with a message naming what is missing)\n"
    "  scores[_<set>].png      distribution of the scores U[j,k] (dataset scores) per\n"
    "                          prediction step k over every episode, q[j,k] marked, and the\n"
    "                          share of episodes with U > q\n"
    "  outcomes.png            success, collision, end status, goal reached, solver and\n"
    "                          predictor failures, per set (run files: per method)\n"
    "Run files: each method's final test set unless --set says otherwise. Each figure is\n"
    "written under a temporary name and renamed when complete; the paths written are printed.\n"
    "Needs a Python with h5py, numpy and matplotlib (Debian: python3-h5py python3-matplotlib,\n"
    "python3-pil for the GIF). Exit status: 0 done; 2 bad option, FILE missing, not HDF5, not\n"
    "an endocp file, or an option that does not fit it (e.g. --episodes out of range); 1 a\n"
    "damaged file or no usable Python.\n"
    "Examples:\n"
    "  endocp plot run.h5                            # first two episodes, into run_plots/\n"
    "  endocp plot run.h5 --episodes 10:13 --steps 0,30,60 --out figs\n"
    "  endocp plot shard-1000.h5 --episodes 1000:1002   # a shard's own episode numbers\n"
    "  endocp plot reproduce-2agent.h5 --set icp/iter_1/test --set icp/iter_2/test\n"
    "  endocp plot run.h5 --animate 4 --python /usr/bin/python3 --json";

// The options, bound to `o`.
void Bind(CLI::App* sub, PlotOptions& o) {
  sub->add_option("file", o.file, "HDF5 file written by endocp simulate, merge or reproduce")
      ->required()
      ->check(InputFile());
  sub->add_option("--out", o.out, "Directory for the figures (created if needed); default: "
                  "<FILE without .h5>_plots");
  sub->add_option("--episodes", o.episodes,
                  "Episodes A:B (B excluded; A: to the end) for the trajectory figures, as "
                  "numbered in the run (a shard of --episode-range A:B holds A..B-1); at most "
                  "200; default: the first two");
  sub->add_option("--steps", o.steps, "Rows t (time t*dt) at which the predictions and "
                  "circles are drawn, e.g. 0,20,40; auto = three steps leading to the ego's "
                  "closest approach")
      ->default_str("auto");
  sub->add_option("--set", o.sets, "Run files only: a set to draw, named as under /sets "
                  "(e.g. icp/iter_2/test; repeat it), or 'all'; default: each method's final "
                  "test set")
      ->allow_extra_args(false);  // one set per --set, so FILE may follow it
  sub->add_option("--animate", o.animate, "Episode of the animation; default: the first "
                  "chosen episode")
      ->check(CLI::NonNegativeNumber);
  sub->add_option("--animation", o.animation, "auto (GIF if Pillow imports, else MP4 if "
                  "ffmpeg is on PATH, else skipped), gif, mp4 or none")
      ->check(CLI::IsMember({"auto", "gif", "mp4", "none"}))
      ->default_str("auto");
  sub->add_option("--dpi", o.dpi, "Resolution of the PNGs [dots per inch] (the animation "
                  "uses at most 80)")
      ->check(CLI::Range(30, 600))
      ->default_str("120");
  sub->add_option("--python", o.python, "Python interpreter for the figures (needs h5py, "
                  "numpy, matplotlib); empty = $ENDOCP_PYTHON if set, else python3 on PATH");
  sub->add_flag("--json", o.output.json, "Print {file, kind, out, figures: [{figure, path, "
                "...}], skipped} as JSON; only it goes to stdout, the paths and notes go to "
                "stderr (schema: docs/json.md)");
  sub->add_flag("--quiet", o.output.quiet, "Print nothing but errors and warnings (with "
                "--json, the document still goes to stdout)");

}

int Run(const PlotOptions& o) {
  int64_t first = 0, end = -1;
  ParseEpisodeRange(o.episodes, "--episodes", first, end);
  CheckSteps(o.steps);
  CheckFile(o.file);
  const PythonChoice python = FindReportPython(o.python, std::getenv("ENDOCP_PYTHON"),
                                               std::getenv("PATH"));
  if (python.path.empty()) {
    if (python.source == "--python") throw UsageError(python.error);
    throw std::runtime_error(python.error);
  }
  if (python.fallback) PrintErr("endocp plot: note: drawing with {}\n", python.source);
  const std::string script = FindDataFile("report/endocp_plot.py");
  if (script.empty())
    throw std::runtime_error("the plot tool (share/endocp/report/endocp_plot.py beside this "
                             "binary) is missing");
  const std::string& missing = python.missing;
  if (!missing.empty())
    throw std::runtime_error(fmt::format(
        "{} (from {}) cannot import {} (apt-get install python3-{}, or choose another Python "
        "with --python or ENDOCP_PYTHON)", python.path, python.source, missing, missing));
  bool created = false;
  const std::string dir = PrepareOut(o, created);

  const CommandOutput console(o.output);
  const std::string manifest = TemporaryPathFor(dir + "/.plot-manifest.json");
  std::vector<std::string> argv = {python.path, script, o.file, "--out", dir,
                                   "--prog", "endocp plot", "--steps", o.steps,
                                   "--animation", o.animation, "--dpi", std::to_string(o.dpi),
                                   "--manifest", manifest};
  if (!o.episodes.empty()) argv.insert(argv.end(), {"--episodes", o.episodes});
  if (o.animate >= 0) argv.insert(argv.end(), {"--animate", std::to_string(o.animate)});
  for (const std::string& s : o.sets) argv.insert(argv.end(), {"--set", s});
  if (o.output.quiet) argv.push_back("--quiet");
  const int status = RunProgram(argv);
  std::string doc_text;
  {
    std::ifstream in(manifest);
    std::stringstream buf;
    buf << in.rdbuf();
    doc_text = buf.str();
  }
  std::remove(manifest.c_str());
  std::error_code ec;
  if (status != 0 && created && std::filesystem::is_empty(dir, ec)) std::filesystem::remove(dir, ec);
  if (status == 1 || status == 2) return status;  // the tool named the file, option or dataset
  if (status != 0) {
    PrintErr("endocp plot: failed: the plot tool ({} {}) {}\n", python.path, script,
               status < 0 ? "did not finish" : fmt::format("exited with status {}", status));
    return 1;
  }
  if (o.output.json) console.Emit(nlohmann::ordered_json::parse(doc_text));
  return 0;
}

}  // namespace

std::function<int()> RegisterPlot(CLI::App& app) {
  auto opts = std::make_shared<PlotOptions>();
  Bind(app.add_subcommand("plot", kHelp), *opts);
  return [opts]() -> int { return Run(*opts); };
}


}  // namespace endocp::cli
