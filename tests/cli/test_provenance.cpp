// Provenance: --version on every command, and the build's identity in every output file's
// root attributes, against independent sources (git itself, the file read with HDF5's C
// API, the train model's text).
#include <cstdio>
#include <fstream>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <hdf5.h>

#include "tests/scratch.h"

namespace {

using ::testing::HasSubstr;
using ::testing::StartsWith;
using endocp::test::CommandResult;
using endocp::test::Endocp;

class Provenance : public endocp::test::ScratchDirTest {};

// The value of the line of `text` that starts with `key` (e.g. "commit "), without it.
std::string Line(const std::string& text, const std::string& key) {
  std::istringstream in(text);
  for (std::string line; std::getline(in, line);)
    if (line.rfind(key, 0) == 0) return line.substr(key.size());
  return "<no line '" + key + "'>";
}

std::string RootStringAttr(const std::string& file, const char* name) {
  std::string value = "<missing>";
  const hid_t f = H5Fopen(file.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  if (f < 0) return value;
  const hid_t a = H5Aopen(f, name, H5P_DEFAULT);
  if (a >= 0) {
    const hid_t t = H5Aget_type(a);
    std::vector<char> buf(H5Tget_size(t) + 1, '\0');
    if (H5Aread(a, t, buf.data()) >= 0) value = buf.data();  // NUL-padded
    H5Tclose(t);
    H5Aclose(a);
  }
  H5Fclose(f);
  return value;
}

// The character set of root attribute `name`, and its bytes up to the padding.
H5T_cset_t RootStringCset(const std::string& file, const char* name) {
  H5T_cset_t cset = H5T_CSET_ERROR;
  const hid_t f = H5Fopen(file.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  if (f < 0) return cset;
  const hid_t a = H5Aopen(f, name, H5P_DEFAULT);
  if (a >= 0) {
    const hid_t t = H5Aget_type(a);
    cset = H5Tget_cset(t);
    H5Tclose(t);
    H5Aclose(a);
  }
  H5Fclose(f);
  return cset;
}

// A --model path is stored byte for byte in `config`; the string is tagged UTF-8 only when
// those bytes are UTF-8 (a 0xff byte is not; "é" as C3 A9 is), else ASCII (raw bytes).
TEST_F(Provenance, AStringIsTaggedUtf8OnlyWhenItsBytesAreUtf8) {
  const std::string data = Path("data.h5"), model = Path("model.h5");
  CommandResult r = Endocp("simulate --episodes 3 --no-progress --out " + data);
  ASSERT_EQ(r.code, 0) << r.output;
  r = Endocp("train --data " + data + " --episodes 0:3 --epochs 1 --hidden 4 --layers 1 "
             "--no-progress --out " + model);
  ASSERT_EQ(r.code, 0) << r.output;
  const std::pair<std::string, H5T_cset_t> names[] = {{"model-\xff.h5", H5T_CSET_ASCII},
                                                      {"mod\xc3\xa8le.h5", H5T_CSET_UTF8},
                                                      {"overlong-\xc0\xaf.h5", H5T_CSET_ASCII}};
  for (const auto& [name, cset] : names) {
    SCOPED_TRACE(name);
    const std::string odd = Path(name), out = Path("out.h5");
    std::remove(out.c_str());
    {
      std::ifstream in(model, std::ios::binary);
      std::ofstream copy(odd, std::ios::binary);
      copy << in.rdbuf();
    }
    r = Endocp("simulate --episodes 1 --predictor lstm --model '" + odd +
               "' --no-progress --out " + out);
    ASSERT_EQ(r.code, 0) << r.output;
    EXPECT_EQ(RootStringCset(out, "config"), cset);
    EXPECT_THAT(RootStringAttr(out, "config"), HasSubstr(odd));
    EXPECT_EQ(RootStringCset(out, "version"), H5T_CSET_UTF8);
  }
}

TEST_F(Provenance, EveryCommandPrintsTheVersion) {
  const CommandResult top = Endocp("--version");
  ASSERT_EQ(top.code, 0) << top.output;
  EXPECT_THAT(top.output, StartsWith("endocp 0."));
  for (const char* line : {"\ncommit ", "\ncompiler ", " build, ISA ", "\nflags ", "\nlibraries tbb="})
    EXPECT_THAT(top.output, HasSubstr(line));
  for (const char* command : {"simulate", "train", "bench", "calibrate", "reproduce", "verify"}) {
    const CommandResult r = Endocp(std::string(command) + " --version");
    EXPECT_EQ(r.code, 0) << command << ": " << r.output;
    EXPECT_EQ(r.output, top.output) << command;
  }
}

// The commit is the one built (this test runs on the build it tests), "-dirty" exactly when
// tracked files differ from it, as git itself says.
TEST_F(Provenance, TheCommitIsGitsHeadWithADirtyMark) {
  const std::string git = std::string("git -C '") + ENDOCP_SOURCE_DIR + "' ";
  const CommandResult head = endocp::test::Run(git + "rev-parse --short=12 HEAD");
  if (head.code != 0) GTEST_SKIP() << "no git checkout: " << head.output;
  const CommandResult status =
      endocp::test::Run(git + "--no-optional-locks status --porcelain --untracked-files=no");
  ASSERT_EQ(status.code, 0) << status.output;
  const std::string want = head.output.substr(0, head.output.find('\n')) +
                           (status.output.empty() ? "" : "-dirty");
  EXPECT_EQ(Line(Endocp("--version").output, "commit "), want)
      << "rebuild after a commit or an edit: the commit is read at build time";
}

TEST_F(Provenance, EveryOutputFileCarriesTheBuild) {
  const std::string version = Endocp("--version").output;
  const std::string run = Path("run.h5");
  CommandResult r = Endocp("simulate --episodes 3 --threads 1 --no-progress --out " + run);
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_EQ(RootStringAttr(run, "version"), Line(version, "endocp "));
  EXPECT_EQ(RootStringAttr(run, "git_commit"), Line(version, "commit "));
  EXPECT_EQ(RootStringAttr(run, "compile_flags"), Line(version, "flags "));
  const std::string compiler_line = Line(version, "compiler ");  // "<compiler>, <type> build, ISA <isa>"
  EXPECT_EQ(RootStringAttr(run, "compiler"), compiler_line.substr(0, compiler_line.find(',')));
  const std::string isa = RootStringAttr(run, "isa");
  EXPECT_EQ(isa, compiler_line.substr(compiler_line.rfind("ISA ") + 4));
  if (isa != "none") {
    EXPECT_THAT(RootStringAttr(run, "compile_flags"), HasSubstr("-march=" + isa));
  }
  EXPECT_THAT(RootStringAttr(run, "compiler"), HasSubstr(".")) << "a compiler and its version";

  // A model file has no root provenance attributes: its `training` text carries the build.
  const std::string model = Path("model.h5");
  r = Endocp("train --data " + run + " --episodes 0:3 --epochs 1 --hidden 4 --layers 1 "
             "--no-progress --out " + model);
  ASSERT_EQ(r.code, 0) << r.output;
  const std::string training = RootStringAttr(model, "training");
  EXPECT_THAT(training, HasSubstr("# build: endocp " + Line(version, "endocp ") + ", commit " +
                                  Line(version, "commit ") + ", "));
  EXPECT_THAT(training, HasSubstr(", ISA " + isa + ", flags " + Line(version, "flags ")));
}

// The paper's open readings and the ACI keys, each set away from its default on the command
// line: the run finishes, prints them, and its stored config (the provenance, read back with
// HDF5's C API) holds each key, so --config of that text gives the same configuration again.
TEST_F(Provenance, ReproduceStoresEveryOpenReadingInItsConfig) {
  const std::string run = Path("run.h5");
  const std::string readings =
      " --rank marginal --stop-rule q --iscp-first-calibration interactive --on-collision "
      "continue --collision-distance 0.9 --aci-eta 0.1 --aci-window 12 --aci-cap 1.5";
  const std::string tiny =
      "reproduce --tune-episodes 16 --cal-episodes 20 --iteration-cal 16 --iteration-tune 8 "
      "--test-episodes 8 --train-epochs 1 --train-hidden 6 --train-layers 1 --eps 0.3 "
      "--delta 0.2 --max-iterations 2 --no-progress --no-report --threads 1";
  const CommandResult r = Endocp(tiny + readings + " --out " + run);
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_THAT(r.output, HasSubstr("rank = marginal, stop-rule = q, iscp-first-calibration = "
                                  "interactive, on-collision = continue, collision-distance = "
                                  "0.9 m"));
  EXPECT_THAT(r.output, HasSubstr("by the q rule; ||q_hat^(r) - q^(r-1)|| <= phi first at r = "));
  const std::string config = RootStringAttr(run, "config");
  for (const char* line : {"rank = \"marginal\"\n", "stop-rule = \"q\"\n",
                           "iscp-first-calibration = \"interactive\"\n",
                           "on-collision = \"continue\"\n", "collision-distance = 0.9\n",
                           "aci-eta = 0.1\n", "aci-window = 12\n", "aci-cap = 1.5\n"}) {
    EXPECT_THAT(config, HasSubstr(line));
  }
  const std::string file = Path("stored.toml");
  std::FILE* out = std::fopen(file.c_str(), "w");
  ASSERT_NE(out, nullptr);
  std::fputs(config.c_str(), out);
  std::fclose(out);
  const CommandResult again = Endocp("reproduce --config " + file + " --print-config");
  ASSERT_EQ(again.code, 0) << again.output;
  const CommandResult direct = Endocp(tiny + readings + " --out " + run + " --print-config");
  EXPECT_EQ(again.output.substr(0, again.output.find("threads =")),
            direct.output.substr(0, direct.output.find("threads =")));
  // A value that is no reading is refused, naming the option or the key (exit 2).
  const CommandResult bad = Endocp("reproduce --stop-rule delta --print-config");
  EXPECT_EQ(bad.code, 2);
  EXPECT_THAT(bad.output, HasSubstr("--stop-rule"));
  const std::string bad_file = Path("bad.toml");
  out = std::fopen(bad_file.c_str(), "w");
  std::fputs("[calibrate]\nrank = \"median\"\n", out);
  std::fclose(out);
  const CommandResult bad_key = Endocp("calibrate --in " + run + " --config " + bad_file);
  EXPECT_EQ(bad_key.code, 2);
  EXPECT_THAT(bad_key.output, HasSubstr("line 2: [calibrate] rank = \"median\": median not in "
                                        "{pac,marginal}"));
}

}  // namespace
