// endocp plot (tools/endocp/plot.cpp, tools/report/endocp_plot.py): every figure is written
// for a simulate file, a shard and a reproduce run file, each a valid PNG that is not blank
// (decoded by Pillow, not by the plotting code); the counts behind the outcome and score
// figures equal counts made here with the C++ reader; bad input is refused, naming the file
// or the option, and leaves nothing behind.
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <set>
#include <string>

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "engine/episode_set_reader.h"
#include "tests/scratch.h"

namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;
using endocp::test::CommandResult;
using endocp::test::Endocp;
using endocp::test::ReadFile;
using Json = nlohmann::json;

const char kPython[] = "/usr/bin/python3";
const char kTinyReproduce[] =
    "reproduce --tune-episodes 16 --cal-episodes 20 --iteration-cal 16 --iteration-tune 8 "
    "--test-episodes 8 --train-epochs 1 --train-hidden 6 --train-layers 1 --eps 0.3 --delta 0.2 "
    "--max-iterations 2 --no-progress --no-report --quiet";

bool PythonHas(const std::string& modules) {
  return std::system((std::string(kPython) + " -c 'import " + modules + "' >/dev/null 2>&1")
                         .c_str()) == 0;
}

class Plot : public endocp::test::ScratchDirTest {
 protected:
  void SetUp() override {
    ScratchDirTest::SetUp();
    if (!PythonHas("h5py, matplotlib, numpy, PIL"))
      GTEST_SKIP() << kPython << " lacks h5py, matplotlib or Pillow";
  }

  // `endocp plot <args> --python /usr/bin/python3 --json`, its stdout parsed.
  Json PlotJson(const std::string& args) {
    const CommandResult r = endocp::test::Run("(" + std::string(ENDOCP_BINARY) + " plot " + args +
                                              " --python " + kPython + " --json 2>/dev/null)");
    EXPECT_EQ(r.code, 0) << r.output;
    return Json::parse(r.output);
  }

  // A PNG by its bytes (signature, IHDR) and by Pillow's decoding: width and height at
  // least `min_side`, more than 20 distinct colours (a blank image has 1), and at least
  // 0.2 % of the pixels in colour, not grey (axes, grid and titles alone are black on white:
  // the data of every figure are drawn in colour).
  void ExpectPicture(const std::string& path, int min_side = 300) {
    SCOPED_TRACE(path);
    const std::string bytes = ReadFile(path);
    ASSERT_GT(bytes.size(), 5000u);
    ASSERT_EQ(bytes.substr(0, 8), std::string("\x89PNG\r\n\x1a\n", 8));
    ASSERT_EQ(bytes.substr(12, 4), "IHDR");
    auto be32 = [&](size_t at) {
      return (static_cast<unsigned char>(bytes[at]) << 24) |
             (static_cast<unsigned char>(bytes[at + 1]) << 16) |
             (static_cast<unsigned char>(bytes[at + 2]) << 8) |
             static_cast<unsigned char>(bytes[at + 3]);
    };
    EXPECT_GE(be32(16), static_cast<unsigned>(min_side));
    EXPECT_GE(be32(20), static_cast<unsigned>(min_side));
    const CommandResult r = endocp::test::Run(
        std::string(kPython) + " -c 'import sys; from PIL import Image; im = Image.open(sys.argv[1]); "
        "rgb = im.convert(\"RGB\"); px = list(rgb.getdata()); "
        "coloured = sum(1 for p in px if max(p) - min(p) > 60); "
        "print(len(rgb.getcolors(1 << 24)), coloured / len(px))' '" + path + "'");
    ASSERT_EQ(r.code, 0) << r.output;
    int colours = 0;
    double coloured = 0.0;
    ASSERT_EQ(std::sscanf(r.output.c_str(), "%d %lf", &colours, &coloured), 2) << r.output;
    EXPECT_GT(colours, 20) << "distinct colours";
    EXPECT_GT(coloured, 0.002) << "share of pixels in colour";
  }

  // A GIF with several frames that are not all the same.
  void ExpectAnimation(const std::string& path) {
    SCOPED_TRACE(path);
    ASSERT_EQ(ReadFile(path).substr(0, 6), "GIF89a");
    const CommandResult r = endocp::test::Run(
        std::string(kPython) + " -c 'import sys; from PIL import Image, ImageSequence; "
        "im = Image.open(sys.argv[1]); frames = [f.convert(\"RGB\").tobytes() for f in "
        "ImageSequence.Iterator(im)]; print(len(frames), len(set(frames)))' '" + path + "'");
    ASSERT_EQ(r.code, 0) << r.output;
    int frames = 0, distinct = 0;
    ASSERT_EQ(std::sscanf(r.output.c_str(), "%d %d", &frames, &distinct), 2) << r.output;
    EXPECT_GE(frames, 10);
    EXPECT_GE(distinct, frames / 2);
  }

  // Every file in `dir`: only the figures, no temporary or manifest file left over.
  std::set<std::string> Listing(const std::string& dir) {
    std::set<std::string> names;
    for (const auto& e : fs::directory_iterator(dir)) names.insert(e.path().filename().string());
    return names;
  }

  // The outcome and score counts of the set `group` of `file`, counted from the C++ reader,
  // against the document's entries for that set.
  void ExpectCountsOfSet(const std::string& file, const std::string& group, const Json& doc) {
    SCOPED_TRACE(group);
    auto reader = endocp::EpisodeSetReader::Open(file, group);
    const int64_t e_count = reader->summary().num_episodes;
    const int n = reader->summary().num_agents, h = reader->summary().horizon;
    const std::vector<double>& q = reader->info().q;  // (N, H)
    endocp::EpisodeRecord rec;
    int64_t success = 0, collision = 0, timeout = 0, ego_goal = 0, fails = 0, solves = 0;
    std::vector<int64_t> above(static_cast<size_t>(n) * h, 0);  // (N, H)
    for (int64_t e = 0; e < e_count; ++e) {
      reader->ReadEpisode(e, rec);
      success += rec.success;
      collision += rec.status == endocp::EpisodeStatus::kCollision;
      timeout += rec.status == endocp::EpisodeStatus::kTimeout;
      ego_goal += rec.reached_goal[0];
      for (int i = 0; i < n; ++i) {
        fails += rec.solver_failures[i];
        solves += rec.solves[i];
        for (int k = 0; k < h; ++k)
          above[i * h + k] += rec.scores[i * h + k] > q[i * h + k] + 1e-9;
      }
    }
    bool found_outcomes = false, found_scores = false;
    for (const Json& fig : doc["figures"]) {
      if (fig["figure"] == "outcomes") {
        for (const Json& s : fig["sets"]) {
          if (s["set"] != group) continue;
          found_outcomes = true;
          const Json& c = s["counts"];
          EXPECT_EQ(c["success"], Json::array({success, e_count}));
          EXPECT_EQ(c["collision"], Json::array({collision, e_count}));
          EXPECT_EQ(c["timeout"], Json::array({timeout, e_count}));
          EXPECT_EQ(c["ego at goal"], Json::array({ego_goal, e_count}));
          EXPECT_EQ(c["solver failures"], Json::array({fails, solves}));
        }
      } else if (fig["figure"] == "scores" && fig["set"] == group) {
        found_scores = true;
        EXPECT_EQ(fig["episodes"], e_count);
        // Agent 0 is the ego, which uses CP, so every other agent's scores are shown.
        for (int j = 1; j < n; ++j) {
          const std::vector<int64_t> want(above.begin() + j * h, above.begin() + (j + 1) * h);
          EXPECT_EQ(fig["above_q"][std::to_string(j)].get<std::vector<int64_t>>(), want) << j;
        }
      }
    }
    EXPECT_TRUE(found_outcomes);
    EXPECT_TRUE(found_scores);
  }
};

TEST_F(Plot, ASimulateFileGetsEveryFigureAndItsCounts) {
  const std::string sim = Path("sim.h5");
  // Agents that ignore each other: collisions beside successes; radii growing over k, so
  // the share of scores above q differs from step to step.
  ASSERT_EQ(Endocp("simulate --episodes 16 --ignore-others --max-time 4.8 --q 0 0.02 0.05 0.1 "
                   "0.15 0.2 0.25 0.3 0.35 0.4 --quiet --out " + sim).code, 0);
  const Json doc = PlotJson(sim + " --out " + Path("figs"));
  EXPECT_EQ(doc["kind"], "simulate file");
  EXPECT_EQ(Listing(Path("figs")),
            (std::set<std::string>{"trajectories_ep0.png", "trajectories_ep1.png", "scores.png",
                                   "outcomes.png", "animation_ep0.gif"}));
  for (const char* png : {"trajectories_ep0.png", "trajectories_ep1.png", "scores.png",
                          "outcomes.png"})
    ExpectPicture(Path("figs/") + png);
  ExpectAnimation(Path("figs/animation_ep0.gif"));
  ExpectCountsOfSet(sim, "/", doc);
  EXPECT_EQ(doc["figures"].size(), 5u);
  EXPECT_TRUE(doc["skipped"].empty());

  // Chosen episodes and steps; the default directory is <file stem>_plots.
  const Json two = PlotJson(sim + " --episodes 3:5 --steps 0,10 --animation none");
  EXPECT_EQ(Listing(Path("sim_plots")),
            (std::set<std::string>{"trajectories_ep3.png", "trajectories_ep4.png", "scores.png",
                                   "outcomes.png"}));
}

TEST_F(Plot, AShardIsPlottedWithTheRunsEpisodeNumbers) {
  const std::string shard = Path("shard.h5");
  ASSERT_EQ(Endocp("simulate --episodes 6 --episode-range 2:5 --max-time 5 --quiet --out " +
                   shard).code, 0);
  PlotJson(shard + " --episodes 3:4 --animation none --out " + Path("figs"));
  EXPECT_TRUE(fs::exists(Path("figs/trajectories_ep3.png")));
  ExpectPicture(Path("figs/trajectories_ep3.png"));
  const CommandResult r = Endocp("plot " + shard + " --episodes 0:1 --python " + kPython);
  EXPECT_EQ(r.code, 2) << r.output;
  EXPECT_THAT(r.output, HasSubstr("--episodes 0:1 is outside the 3 episodes of simulate "
                                  "(episodes 2..4)"));
}

TEST_F(Plot, ARunFileGetsEveryFigurePerMethod) {
  const std::string run = Path("run.h5");
  ASSERT_EQ(endocp::test::Run("cd '" + Path("") + "' && " + ENDOCP_BINARY + " " + kTinyReproduce +
                              " --out " + run).code, 0);
  const Json doc = PlotJson(run + " --episodes 1:2 --out " + Path("figs"));
  EXPECT_EQ(doc["kind"], "run file");
  EXPECT_EQ(Listing(Path("figs")),
            (std::set<std::string>{"trajectories_ep1.png", "scores_ncp.png", "scores_bcp.png",
                                   "scores_icp.png", "scores_iscp.png", "scores_aci.png",
                                   "outcomes.png", "animation_ep1.gif"}));
  for (const auto& name : Listing(Path("figs")))
    if (name.size() > 4 && name.substr(name.size() - 4) == ".png") ExpectPicture(Path("figs/") + name);
  ExpectAnimation(Path("figs/animation_ep1.gif"));
  // The default sets are each method's final test set, e.g. ncp's only row /sets/ncp/test.
  std::set<std::string> sets;
  for (const Json& fig : doc["figures"])
    if (fig["figure"] == "scores") sets.insert(fig["set"].get<std::string>());
  EXPECT_EQ(sets.count("/sets/ncp/test"), 1u);
  EXPECT_EQ(sets.size(), 5u);  // ncp, bcp, icp, iscp and aci
  for (const std::string& s : sets) ExpectCountsOfSet(run, s, doc);

  // Sets by name, here of the synthetic run file of tools/report/make_synthetic_run.py.
  const std::string syn = Path("syn.h5");
  ASSERT_EQ(endocp::test::Run(std::string(kPython) + " " + ENDOCP_SOURCE_DIR +
                              "/tools/report/make_synthetic_run.py " + syn).code, 0);
  const Json named = PlotJson(syn + " --set icp/iter_2/test --set bcp/cal --animation none "
                              "--out " + Path("syn"));
  EXPECT_EQ(Listing(Path("syn")),
            (std::set<std::string>{"trajectories_ep0.png", "trajectories_ep1.png",
                                   "scores_icp_iter_2_test.png", "scores_bcp_cal.png",
                                   "outcomes.png"}));
  ExpectPicture(Path("syn/scores_icp_iter_2_test.png"));
  // (The synthetic file has no predictor_failures, so the C++ reader, which the counts are
  // checked with, refuses it; the outcome figure leaves that bar out.)
  EXPECT_EQ(named["figures"].back()["sets"][0]["counts"].count("predictor failures"), 0u);
}

TEST_F(Plot, BadInputIsRefusedNamingTheFileOrTheOptionAndLeavesNothing) {
  const std::string sim = Path("sim.h5");
  ASSERT_EQ(Endocp("simulate --episodes 3 --max-time 3 --quiet --out " + sim).code, 0);
  const std::string py = std::string(" --python ") + kPython;
  struct Case {
    std::string args;
    int code;
    std::string message;
  };
  std::ofstream(Path("text.h5")) << "not an HDF5 file\n";
  ASSERT_EQ(endocp::test::Run(std::string(kPython) + " -c 'import h5py; h5py.File(\"" +
                              Path("other.h5") + "\", \"w\")[\"x\"] = [1]'").code, 0);
  const std::string out = " --out " + Path("out");
  const Case cases[] = {
      {Path("none.h5") + py + out, 2, "file: '" + Path("none.h5") + "' does not exist"},
      {Path("") + py + out, 2, "is a directory, not a file"},
      {Path("text.h5") + py + out, 2, "not an HDF5 file"},
      {Path("other.h5") + py + out, 2, "not an endocp simulate or run file"},
      {sim + " --episodes 3:4" + py + out, 2, "--episodes 3:4 is outside the 3 episodes"},
      {sim + " --episodes 2:" + py + " --animate 7" + out, 2, "--animate 7 is outside"},
      {sim + " --episodes 5" + py + out, 2, "--episodes '5': expected A:B"},
      {sim + " --steps 1,-2" + py + out, 2, "--steps '1,-2'"},
      {sim + " --set ncp/test" + py + out, 2, "--set applies to run files"},
      {sim + " --dpi 5" + py + out, 2, "--dpi"},
      {sim + " --animation webm" + py + out, 2, "--animation"},
      {sim + " --python " + Path("nope") + out, 2, "--python '" + Path("nope") + "'"},
      {sim + py + " --out " + sim, 2, "--out '" + sim + "': cannot create the directory"},
  };
  for (const Case& c : cases) {
    const CommandResult r = Endocp("plot " + c.args);
    EXPECT_EQ(r.code, c.code) << c.args << "\n" << r.output;
    EXPECT_THAT(r.output, HasSubstr(c.message)) << c.args;
    EXPECT_FALSE(fs::exists(Path("out"))) << c.args;
  }

  // A file without its scores is damaged: exit 1, naming the dataset.
  fs::copy_file(sim, Path("damaged.h5"));
  ASSERT_EQ(endocp::test::Run(std::string(kPython) + " -c 'import h5py; del h5py.File(\"" +
                              Path("damaged.h5") + "\", \"r+\")[\"scores\"]'").code, 0);
  const CommandResult damaged = Endocp("plot " + Path("damaged.h5") + py + out);
  EXPECT_EQ(damaged.code, 1) << damaged.output;
  EXPECT_THAT(damaged.output, HasSubstr("required dataset '/scores' is missing"));
  EXPECT_FALSE(fs::exists(Path("out")));

  // A figure that cannot be put in place (a directory holds its name) fails the command and
  // leaves no partial or temporary file.
  fs::create_directories(Path("out/outcomes.png"));
  const CommandResult blocked = Endocp("plot " + sim + py + " --animation none" + out);
  EXPECT_NE(blocked.code, 0) << blocked.output;
  for (const auto& name : Listing(Path("out"))) EXPECT_EQ(name.find(".tmp-"), std::string::npos) << name;
}

// The program as installed: bin/endocp and share/endocp/report/ in a prefix of its own. plot
// runs the tools of that prefix with ENDOCP_PYTHON's interpreter when --python is not
// given; an interpreter without matplotlib, or no tool beside the binary, is one line.
TEST_F(Plot, AnInstalledBinaryRunsTheToolBesideItWithTheChosenPython) {
  const std::string sim = Path("sim.h5");
  ASSERT_EQ(Endocp("simulate --episodes 2 --max-time 3 --quiet --out " + sim).code, 0);
  fs::create_directories(Path("prefix/bin"));
  fs::create_directories(Path("prefix/share/endocp/report"));
  fs::copy_file(ENDOCP_BINARY, Path("prefix/bin/endocp"));
  for (const char* tool : {"endocp_plot.py", "endocp_report.py"})
    fs::copy_file(std::string(ENDOCP_SOURCE_DIR) + "/tools/report/" + tool,
                  Path("prefix/share/endocp/report/") + tool);
  const std::string endocp = Path("prefix/bin/endocp");
  CommandResult r = endocp::test::Run("ENDOCP_PYTHON=" + std::string(kPython) + " " + endocp +
                                      " plot " + sim + " --animation none --out " + Path("figs"));
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_THAT(r.output, HasSubstr(Path("figs/outcomes.png")));
  ExpectPicture(Path("figs/outcomes.png"));

  // An interpreter that cannot import matplotlib: named with where it came from; exit 1.
  fs::create_directories(Path("py"));
  std::ofstream(Path("py/python3")) << "#!/bin/sh\n[ \"$2\" = \"import matplotlib\" ] && exit 1\n"
                                       "exec " << kPython << " \"$@\"\n";
  fs::permissions(Path("py/python3"), fs::perms::owner_all);
  r = endocp::test::Run("ENDOCP_PYTHON=" + Path("py/python3") + " " + endocp + " plot " + sim +
                        " --out " + Path("figs2"));
  EXPECT_EQ(r.code, 1) << r.output;
  EXPECT_THAT(r.output, HasSubstr(Path("py/python3") + " (from ENDOCP_PYTHON) cannot import "
                                  "matplotlib (apt-get install python3-matplotlib"));
  EXPECT_FALSE(fs::exists(Path("figs2")));

  fs::remove(Path("prefix/share/endocp/report/endocp_plot.py"));
  r = endocp::test::Run(endocp + " plot " + sim + " --python " + kPython + " --out " +
                        Path("figs3"));
  EXPECT_EQ(r.code, 1) << r.output;
  EXPECT_THAT(r.output, HasSubstr("the plot tool (share/endocp/report/endocp_plot.py beside this "
                                  "binary) is missing"));
}

TEST_F(Plot, WithoutAnAnimationWriterTheAnimationIsSkippedByName) {
  const std::string sim = Path("sim.h5");
  ASSERT_EQ(Endocp("simulate --episodes 2 --max-time 3 --quiet --out " + sim).code, 0);
  // --animation mp4 needs ffmpeg on PATH; a PATH without it makes the command say so.
  const CommandResult r = endocp::test::Run("PATH=/nonexistent " + std::string(ENDOCP_BINARY) +
                                            " plot " + sim + " --animation mp4 --python " +
                                            kPython + " --out " + Path("figs"));
  EXPECT_EQ(r.code, 0) << r.output;
  EXPECT_THAT(r.output, HasSubstr("animation skipped: ffmpeg is not on PATH"));
  EXPECT_TRUE(fs::exists(Path("figs/outcomes.png")));
}

}  // namespace
