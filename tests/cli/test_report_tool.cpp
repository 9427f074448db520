// The report tool and its Python (tools/endocp/report_tool.h): the interpreter comes from
// --python, then ENDOCP_PYTHON, then python3 on PATH; the tool is found beside the binary,
// not at a baked-in source path; a Python without a module gets one clear line.
#include <sys/stat.h>

#include <filesystem>
#include <fstream>
#include <string>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "tests/scratch.h"
#include "tools/endocp/report_tool.h"

namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;
using ::testing::Not;
using endocp::cli::FindPython;
using endocp::cli::PythonChoice;
using endocp::test::CommandResult;
using endocp::test::ReadFile;


// Tiny budgets, one method: about a second.
const char kTinyReproduce[] =
    " reproduce --tune-episodes 16 --cal-episodes 20 --iteration-cal 16 --iteration-tune 8 "
    "--test-episodes 8 --train-epochs 1 --train-hidden 6 --train-layers 1 --eps 0.3 --delta 0.2 "
    "--max-iterations 2 --no-progress --methods ncp";

class ReportTool : public endocp::test::ScratchDirTest {
 protected:
  // An executable shell script `dir`/`name` with `body`; returns its path.
  std::string Script(const std::string& dir, const std::string& name, const std::string& body) {
    fs::create_directories(Path(dir));
    const std::string path = Path(dir + "/" + name);
    std::ofstream(path) << "#!/bin/sh\n" << body;
    chmod(path.c_str(), 0755);
    return path;
  }
  // A fake interpreter that logs "<label> <args>" to log.txt; `-c import <missing>` fails.
  std::string FakePython(const std::string& dir, const std::string& label,
                         const std::string& missing = "none") {
    return Script(dir, "python3",
                  "echo \"" + label + " $*\" >> '" + Path("log.txt") + "'\n"
                  "[ \"$2\" = \"import " + missing + "\" ] && exit 1\nexit 0\n");
  }
};

TEST_F(ReportTool, TheFlagComesFirstThenTheEnvironmentThenPath) {
  const std::string flag = FakePython("a", "flag"), env = FakePython("b", "env");
  const std::string on_path = FakePython("c", "path");
  const std::string path = Path("empty") + ":" + Path("c");

  PythonChoice c = FindPython(flag, env.c_str(), path.c_str());
  EXPECT_EQ(c.path, flag);
  EXPECT_EQ(c.source, "--python");
  c = FindPython("", env.c_str(), path.c_str());
  EXPECT_EQ(c.path, env);
  EXPECT_EQ(c.source, "ENDOCP_PYTHON");
  c = FindPython("", "", path.c_str());  // an empty ENDOCP_PYTHON is unset
  EXPECT_EQ(c.path, on_path);
  EXPECT_EQ(c.source, "PATH");
  c = FindPython("", nullptr, path.c_str());
  EXPECT_EQ(c.path, on_path);

  // A bare name is looked up on PATH, for the flag and the variable alike.
  EXPECT_EQ(FindPython("python3", nullptr, path.c_str()).path, on_path);
  EXPECT_EQ(FindPython("", "python3", (Path("b") + ":" + Path("c")).c_str()).path, env);
}

// A python3 on PATH without h5py (a pyenv shim, say) once made reproduce and plot skip the
// figures although Debian's interpreter had every module: the fallback is used then, and
// says why; an explicit choice is kept even when it lacks modules.
TEST_F(ReportTool, WithoutAChoiceAPythonThatLacksTheModulesGivesWayToTheFallback) {
  using endocp::cli::FindReportPython;
  const std::string shim = FakePython("shim", "shim", "h5py");
  const std::string system = FakePython("system", "system");
  const std::string path = Path("shim");
  PythonChoice c = FindReportPython("", nullptr, path.c_str(), system);
  EXPECT_EQ(c.path, system);
  EXPECT_TRUE(c.fallback);
  EXPECT_THAT(c.source, HasSubstr("python3 on PATH (" + shim + ") cannot import h5py"));
  c = FindReportPython("", nullptr, Path("empty").c_str(), system);
  EXPECT_EQ(c.path, system);
  EXPECT_THAT(c.source, HasSubstr("there is no python3 on PATH"));
  // A python3 on PATH with every module, and any explicit choice, are kept.
  const std::string good = FakePython("good", "good");
  EXPECT_EQ(FindReportPython("", nullptr, Path("good").c_str(), system).path, good);
  c = FindReportPython(shim, nullptr, path.c_str(), system);
  EXPECT_EQ(c.path, shim);
  EXPECT_FALSE(c.fallback);
  EXPECT_EQ(FindReportPython("", shim.c_str(), path.c_str(), system).path, shim);
  // A fallback that lacks the modules too is no better: the PATH choice stands.
  const std::string bare = FakePython("bare", "bare", "numpy");
  EXPECT_EQ(FindReportPython("", nullptr, path.c_str(), bare).path, shim);
}

TEST_F(ReportTool, AnInterpreterThatIsNotThereIsNamedWithItsSource) {
  const std::string path = Path("empty");
  PythonChoice c = FindPython(Path("nope/python"), nullptr, path.c_str());
  EXPECT_TRUE(c.path.empty());
  EXPECT_THAT(c.error, HasSubstr("--python '" + Path("nope/python") + "' is not an executable"));
  c = FindPython("", "pythonX", path.c_str());
  EXPECT_TRUE(c.path.empty());
  EXPECT_THAT(c.error, HasSubstr("ENDOCP_PYTHON 'pythonX' is not on PATH"));
  c = FindPython("", nullptr, path.c_str());
  EXPECT_TRUE(c.path.empty());
  EXPECT_THAT(c.error, HasSubstr("no python3 on PATH"));
  // A directory or a file without the execute bit is no interpreter.
  std::ofstream(Path("plain")) << "#!/bin/sh\n";
  EXPECT_TRUE(FindPython(Path("plain"), nullptr, path.c_str()).path.empty());
  EXPECT_TRUE(FindPython(dir_.string(), nullptr, path.c_str()).path.empty());
}

// The program as installed: bin/endocp and share/endocp/report/ in a prefix of its own,
// with a stand-in report tool. reproduce runs the tool of that prefix with --python's
// interpreter, although ENDOCP_PYTHON and PATH offer others.
TEST_F(ReportTool, ReproduceRunsTheToolBesideTheBinaryWithTheChosenPython) {
  fs::create_directories(Path("prefix/bin"));
  fs::copy_file(ENDOCP_BINARY, Path("prefix/bin/endocp"));
  const std::string tool = Script("prefix/share/endocp/report", "endocp_report.py", "exit 0\n");
  const std::string flag = FakePython("a", "flag"), env = FakePython("b", "env");
  FakePython("c", "path");
  const std::string endocp = Path("prefix/bin/endocp");
  const std::string environment = "cd '" + Path("") + "' && ENDOCP_PYTHON='" + env + "' PATH='" +
                                  Path("c") + ":/usr/bin:/bin' ";

  CommandResult r = endocp::test::Run(environment + endocp + kTinyReproduce + " --python " + flag);
  ASSERT_EQ(r.code, 0) << r.output;
  const std::string log = ReadFile(Path("log.txt"));
  EXPECT_THAT(log, HasSubstr("flag " + fs::canonical(tool).string() + " reproduce.h5 --out"));
  EXPECT_THAT(log, Not(HasSubstr("env"))) << log;
  EXPECT_THAT(log, Not(HasSubstr("path"))) << log;
  EXPECT_THAT(r.output, HasSubstr("figures: reproduce_report"));

  // Without --python, ENDOCP_PYTHON's interpreter; it lacks matplotlib: one line says so.
  FakePython("b", "env", "matplotlib");
  fs::remove(Path("log.txt"));
  r = endocp::test::Run(environment + endocp + kTinyReproduce);
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_THAT(ReadFile(Path("log.txt")), Not(HasSubstr("path")));
  const size_t at = r.output.find("figures: skipped: " + env + " (from ENDOCP_PYTHON) cannot "
                                  "import matplotlib (apt-get install python3-matplotlib");
  ASSERT_NE(at, std::string::npos) << r.output;
  const std::string line = r.output.substr(at, r.output.find('\n', at) - at);
  EXPECT_THAT(line, HasSubstr("to draw them later run: " + env + " " +
                              fs::canonical(tool).string() + " reproduce.h5 --out reproduce_report"));
  EXPECT_EQ(r.output.find("figures", at + line.size()), std::string::npos) << "one line";

  // No tool beside the binary: said once; the source tree's tool is not used instead.
  fs::remove_all(Path("prefix/share"));
  r = endocp::test::Run(environment + endocp + kTinyReproduce + " --python " + flag);
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_THAT(r.output, HasSubstr("figures: skipped: the report tool "
                                  "(share/endocp/report/endocp_report.py beside this binary) is missing"));
}

}  // namespace
