// Config files as `--config` reads them (standard TOML through toml++), through the endocp
// program: hostile TOML must get a clear error naming the config file and the key, and
// `--print-config` output must read back unchanged (docs/fuzzing.md, findings C1-C7).
//
// The independent reference for what a config value means is the command line: a value
// read from a file must give the same effective configuration as the same value passed as
// an argument (which no TOML code touches), and, once, the same output file on disk.
#include <stdlib.h>
#include <sys/wait.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "tests/scratch.h"

namespace endocp {
namespace {

using ::testing::HasSubstr;
using ::testing::Not;
using test::CommandResult;
using test::Endocp;

class TempDir : public test::NonUtf8TempDir {
 public:
  TempDir() : NonUtf8TempDir("endocp_config") {}
};

// A temporary directory whose path is UTF-8, for configs that name files in it: TOML
// cannot hold the path of a TempDir.
class Utf8TempDir {
 public:
  Utf8TempDir() {
    std::string pattern = ::testing::TempDir() + "endocp_config_utf8_XXXXXX";
    EXPECT_NE(mkdtemp(pattern.data()), nullptr) << "mkdtemp " << pattern;
    path_ = pattern;
  }
  ~Utf8TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  std::string File(const std::string& name) const { return path_ + "/" + name; }

 private:
  std::string path_;
};

std::string WriteConfig(const TempDir& dir, const std::string& name, const std::string& text) {
  const std::string path = dir.File(name);
  std::ofstream(path, std::ios::binary) << text;
  return path;
}

// Paths are single-quoted for the shell; the test paths hold no quote.
std::string Q(const std::string& s) { return "'" + s + "'"; }

// `endocp <command> --config <file holding text> <args>`; the file's path is in `*path`.
CommandResult WithConfig(const TempDir& dir, const std::string& text, std::string* path = nullptr,
                         const std::string& args = "--print-config",
                         const std::string& command = "simulate") {
  const std::string file = WriteConfig(dir, "config.toml", text);
  if (path != nullptr) *path = file;
  return Endocp(command + " --config " + Q(file) + " " + args);
}

// The line "key = ..." of a --print-config output ("" if there is none).
std::string LineOf(const std::string& printed, const std::string& key) {
  std::istringstream in(printed);
  for (std::string line; std::getline(in, line);)
    if (line.rfind(key + " = ", 0) == 0) return line;
  return "";
}

// Bounds printed unreadably: a run of 20 or more digits (DBL_MAX as %f) or 0.000000.
bool HasUnreadableNumber(const std::string& s) {
  size_t run = 0;
  for (char c : s) {
    run = c >= '0' && c <= '9' ? run + 1 : 0;
    if (run >= 20) return true;
  }
  return s.find("0.000000") != std::string::npos;
}

// How main() reports every usage error: exit status 2 and one message, which here must
// name the config file byte for byte and contain each of `parts`.
void ExpectRefused(const CommandResult& r, const std::string& file,
                   const std::vector<std::string>& parts) {
  EXPECT_EQ(r.code, 2) << r.output;
  EXPECT_THAT(r.output, HasSubstr("config file '" + file + "'"));
  for (const std::string& p : parts) EXPECT_THAT(r.output, HasSubstr(p));
}

TEST(ConfigFile, ConfigAtNonUtf8PathIsRead) {
  TempDir dir;
  const std::string cfg = WriteConfig(dir, "cfg-\xff\xfe.toml", "[simulate]\nagents = 3\n");
  const CommandResult r = Endocp("simulate --config " + Q(cfg) + " --print-config");
  EXPECT_EQ(r.code, 0) << r.output;
  EXPECT_THAT(r.output, HasSubstr("agents = 3"));
}

// A config error names the config file, the key and what was expected, as every other
// bad input does.
TEST(ConfigFile, ErrorsNameTheFileAndTheKey) {
  TempDir dir;
  struct Case {
    const char* name;
    std::string text;
    std::vector<std::string> parts;
  };
  const Case cases[] = {
      {"unknown-key.toml", "[simulate]\nagnets = 3\n", {"agnets"}},
      {"out-of-range.toml", "[simulate]\nagents = 99\n", {"agents", "2", "8"}},
      {"not-a-number.toml", "[simulate]\nseed = \"x\"\n", {"seed"}},
      {"negative-seed.toml", "[simulate]\nseed = -1\n", {"seed"}},
      {"unterminated.toml", "[simulate]\nout = \"abc\n", {"out"}},
  };
  for (const Case& c : cases) {
    const std::string cfg = WriteConfig(dir, c.name, c.text);
    SCOPED_TRACE(c.name);
    const CommandResult r = Endocp("simulate --config " + Q(cfg) + " --print-config");
    EXPECT_EQ(r.code, 2) << r.output;
    EXPECT_THAT(r.output, HasSubstr(cfg)) << "the message should name the config file";
    for (const std::string& p : c.parts) EXPECT_THAT(r.output, HasSubstr(p));
  }
}

// `--print-config > f` then `--config f` must give back the same configuration, whatever
// characters the values hold (README: the printed configuration is readable by --config).
TEST(ConfigFile, PrintedConfigReadsBackUnchanged) {
  TempDir dir;
  for (const std::string& out : {std::string("plain.h5"), std::string("C:\\\\runs\\\\a.h5"),
                                std::string("say \\\"hi\\\".h5"), std::string("tab\\tname.h5")}) {
    SCOPED_TRACE(out);
    const std::string first = WriteConfig(dir, "first.toml", "[simulate]\nout = \"" + out + "\"\n");
    const CommandResult a = Endocp("simulate --config " + Q(first) + " --print-config");
    ASSERT_EQ(a.code, 0) << a.output;
    const std::string second = WriteConfig(dir, "second.toml", a.output);
    const CommandResult b = Endocp("simulate --config " + Q(second) + " --print-config");
    ASSERT_EQ(b.code, 0) << b.output;
    EXPECT_EQ(a.output, b.output);
  }
}

// C1: each kind of config error names the file, the line and the key, and says what was
// expected. The bad line is never the first, so the line number is checked for real.
TEST(ConfigFile, C1ErrorsNameFileLineKeyAndWhatWasExpected) {
  TempDir dir;
  struct Case {
    std::string text;
    std::vector<std::string> parts;
  };
  const std::string head = "# a comment\n[simulate]\nagents = 3\n";  // the bad line is line 4
  const Case cases[] = {
      {head + "agnets = 3\n", {"line 4", "agnets", "unknown key", "agents"}},
      {head + "horizon = 0\n", {"line 4", "horizon = 0", "from 1 to"}},
      // Checks of several fields (the settings' Validate) and of the radii (BuildRadii)
      // name the key that is refused.
      {head + "min-separation = 13\n", {"line 4", "min-separation = 13", "cannot be met"}},
      {head + "q = [0.1, 0.2]\n", {"line 4", "q = [0.1, 0.2]", "1 or H = 10"}},
      {head + "episodes = 2.5\n", {"line 4", "episodes = 2.5", "expected an integer", "float"}},
      {head + "solver = 3\n", {"line 4", "solver = 3", "expected a \"string\"", "integer"}},
      {head + "solver = \"cplex\"\n", {"line 4", "solver", "cplex", "native"}},
      {head + "others-use-q = 1\n", {"line 4", "others-use-q = 1", "true or false"}},
      {head + "q = [0.1, \"x\"]\n", {"line 4", "q = [0.1, \"x\"]", "number", "string"}},
      {head + "episodes = 4 5\n", {"line 4", "[simulate] episodes", "expected a comment", "'5'"}},
      {head + "seed = two\n", {"line 4", "[simulate] seed", "expected 'true'", "'tw'"}},
      {head + "episodes =\n", {"line 4", "[simulate] episodes", "expected value"}},
      {head + "print-config = true\n", {"line 4", "print-config", "command-line option"}},
      {head + "[simulate.sub]\n", {"line 4", "unknown section [simulate.sub]", "[train]"}},
      {head + "[bogus]\n", {"line 4", "unknown section [bogus]"}},
      {head + "[train]\nagents = 3\n", {"line 5", "[train] agents", "[simulate]"}},
      {"# a comment\n\nagents = 3\n", {"line 3", "agents", "outside any section"}},
      {head + "\"quoted key\" = 1\n", {"line 4", "\"quoted key\"", "unknown key"}},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(c.text);
    std::string path;
    ExpectRefused(WithConfig(dir, c.text, &path), path, c.parts);
  }
  // An error found by an option's own check, after the value was read, names them too.
  std::string path;
  ExpectRefused(WithConfig(dir, "[calibrate]\n\nin = \"/nonexistent/x.h5\"\n", &path, "",
                           "calibrate"),
                path, {"line 3", "[calibrate] in = \"/nonexistent/x.h5\"", "/nonexistent/x.h5"});
}

// C2: values with backslashes, quotes and control characters read back unchanged, and
// mean what TOML says: the same as the decoded text given on the command line.
TEST(ConfigFile, C2EscapesMeanWhatTomlSaysAndRoundTrip) {
  TempDir dir;
  struct Case {
    std::string toml;     // the value as written in the file
    std::string decoded;  // what it means, for the command line
  };
  const Case cases[] = {
      {R"("C:\\runs\\a.h5")", "C:\\runs\\a.h5"},
      {R"('C:\runs\a.h5')", "C:\\runs\\a.h5"},  // a literal string: no escapes
      {R"("say \"hi\".h5")", "say \"hi\".h5"},
      {R"("a\tb\\n")", "a\tb\\n"},
      {R"("caf\u00e9 \U0001F600.h5")", "caf\xc3\xa9 \xf0\x9f\x98\x80.h5"},
      {R"("back\bspace\fform\rret.h5")", "back\bspace\fform\rret.h5"},
      {R"("""two
lines.h5""")", "two\nlines.h5"},
      {R"("""joined \
      here.h5""")", "joined here.h5"},
      {R"('''raw \n ''' )", "raw \\n "},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(c.toml);
    std::string path;
    const CommandResult from_file = WithConfig(dir, "[simulate]\nout = " + c.toml + "\n", &path);
    ASSERT_EQ(from_file.code, 0) << from_file.output;
    const CommandResult from_args = Endocp("simulate --out " + Q(c.decoded) + " --print-config");
    ASSERT_EQ(from_args.code, 0) << from_args.output;
    EXPECT_EQ(from_file.output, from_args.output);
    // The printed text reads back to itself.
    const CommandResult again = WithConfig(dir, from_file.output);
    EXPECT_EQ(again.output, from_file.output);
  }
  std::string path;
  ExpectRefused(WithConfig(dir, "[simulate]\nout = \"a\x01z.h5\"\n", &path), path,
                {"line 2", "[simulate] out", "control characters"});
  ExpectRefused(WithConfig(dir, "[simulate]\nout = \"a\\qz.h5\"\n", &path), path,
                {"line 2", "[simulate] out", "unknown escape sequence"});
  ExpectRefused(WithConfig(dir, "[simulate]\nout = \"a\\u12\"\n", &path), path,
                {"line 2", "[simulate] out", "expected hex digit"});
  ExpectRefused(WithConfig(dir, "[simulate]\nout = \"a\\uD800\"\n", &path), path,
                {"line 2", "[simulate] out", "surrogates"});
  ExpectRefused(WithConfig(dir, "[simulate]\nout = \"a\\u0000\"\n", &path), path,
                {"line 2", "[simulate] out", "NUL"});
}

// C2, end to end: the file a config names is the file the run writes.
TEST(ConfigFile, C2EscapedOutputPathIsThePathWritten) {
  Utf8TempDir dir;
  const std::string name = "run \"1\"\t\\ #x.h5";
  const std::string toml_path = "\"" + dir.File("run \\\"1\\\"\\t\\\\ #x.h5") + "\"";
  const std::string config = dir.File("c.toml");
  std::ofstream(config, std::ios::binary)
      << "[simulate]\nout = " + toml_path + "\nepisodes = 1\nmax-time = 0.5\nno-progress = true\n";
  const CommandResult r = Endocp("simulate --config " + Q(config));
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_TRUE(std::filesystem::exists(dir.File(name))) << r.output;
}

// C3: '#' inside a string is part of it; after the value it starts a comment.
TEST(ConfigFile, C3HashInsideAStringIsKept) {
  TempDir dir;
  const CommandResult r = WithConfig(
      dir, "[simulate]\nout = \"run#1.h5\" # the first run\nmodel = 'm#2.h5'#\n");
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_EQ(LineOf(r.output, "out"), "out = \"run#1.h5\"");
  EXPECT_EQ(LineOf(r.output, "model"), "model = \"m#2.h5\"");
}

// C4: an unterminated string, multi-line string or array is refused, naming the file, the
// line where it starts and the key.
TEST(ConfigFile, C4UnterminatedValuesAreRefused) {
  TempDir dir;
  struct Case {
    std::string text;
    std::string line;
  };
  const Case cases[] = {
      {"[simulate]\nagents = 3\nout = \"abc\nseed = 2\n", "line 3"},
      {"[simulate]\nagents = 3\nout = 'abc\n", "line 3"},
      {"[simulate]\nagents = 3\nout = \"abc", "line 3"},  // at the end of the file
      {"[simulate]\nagents = 3\nout = \"\"\"abc\n\nseed = 2\n", "line 3"},
      {"[simulate]\nagents = 3\nmodel = '''abc''\n", "line 3"},
      {"[simulate]\nagents = 3\nq = [0.1,\n 0.2\n", "line 3"},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(c.text);
    std::string path;
    const CommandResult r = WithConfig(dir, c.text, &path);
    ExpectRefused(r, path, {c.line, "unterminated"});
    EXPECT_THAT(r.output, ::testing::AnyOf(HasSubstr("[simulate] out"), HasSubstr("[simulate] q"),
                                           HasSubstr("[simulate] model")));
  }
}

// C5: a negative or too large value for an unsigned option is refused, from a file and from
// the command line, instead of wrapping to 2^64 - 1. The largest is 2^63 - 1, the largest
// TOML integer, so that every printed configuration is TOML; it reads back.
TEST(ConfigFile, C5NegativeSeedIsRefused) {
  TempDir dir;
  for (const char* key : {"seed", "set-id", "fault-seed"}) {
    SCOPED_TRACE(key);
    std::string path;
    ExpectRefused(WithConfig(dir, std::string("[simulate]\n") + key + " = -1\n", &path), path,
                  {"line 2", key, "-1", "from 0 to 9223372036854775807"});
    const CommandResult cli = Endocp(std::string("simulate --") + key + " -1 --print-config");
    EXPECT_EQ(cli.code, 2) << cli.output;
    EXPECT_THAT(cli.output, HasSubstr(std::string("--") + key));
  }
  std::string path;
  for (const char* big : {"9223372036854775808", "18446744073709551615", "0xffffffffffffffff"}) {
    SCOPED_TRACE(big);
    ExpectRefused(WithConfig(dir, std::string("[simulate]\nagents = 3\nseed = ") + big + "\n",
                             &path),
                  path, {"line 3", "[simulate] seed", big, "at most 9223372036854775807 (2^63 - 1)"});
    const CommandResult cli = Endocp(std::string("simulate --seed ") + big + " --print-config");
    EXPECT_EQ(cli.code, 2) << cli.output;
    EXPECT_THAT(cli.output, HasSubstr("--seed: expected an integer from 0 to 9223372036854775807"));
  }
  const CommandResult max = WithConfig(dir, "[simulate]\nseed = 9223372036854775807\n");
  ASSERT_EQ(max.code, 0) << max.output;
  EXPECT_EQ(LineOf(max.output, "seed"), "seed = 9223372036854775807");
  EXPECT_EQ(WithConfig(dir, max.output).output, max.output);
}

// C6: comments are allowed after a header, after values, inside arrays and alone.
TEST(ConfigFile, C6CommentsAfterHeadersAreAccepted) {
  TempDir dir;
  const CommandResult r = WithConfig(dir,
                                     "# top\n"
                                     "[simulate] # the world\n"
                                     "agents = 3 # three\n"
                                     "   # indented\n"
                                     "q = [ # radii\n"
                                     "  0.5, # first\n"
                                     "]\n"
                                     "[ train ]#no space\n");
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_EQ(LineOf(r.output, "agents"), "agents = 3");
  EXPECT_EQ(LineOf(r.output, "q"), "q = [0.5]");
}

// C7: NaN and infinities are refused wherever a number is expected, from a file and from
// the command line, and range messages print their bounds as numbers a person reads.
TEST(ConfigFile, C7NonFiniteNumbersAreRefusedReadably) {
  TempDir dir;
  struct Case {
    std::string key, value;
  };
  const Case cases[] = {
      {"diameter", "nan"}, {"goal-radius", "inf"},  {"max-time", "-inf"}, {"accel-min", "nan"},
      {"q", "[0.1, nan]"}, {"steer-max", "+inf"}, {"fault-solve-fail", "-nan"},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(c.key + " = " + c.value);
    std::string path;
    const CommandResult r = WithConfig(dir, "[simulate]\n" + c.key + " = " + c.value + "\n", &path);
    ExpectRefused(r, path, {"line 2", c.key, "finite"});
    EXPECT_FALSE(HasUnreadableNumber(r.output)) << r.output;
  }
  for (const char* args : {"--goal-radius inf", "--diameter nan", "--q nan", "--accel-min -inf"}) {
    SCOPED_TRACE(args);
    const CommandResult r = Endocp(std::string("simulate ") + args + " --print-config");
    EXPECT_EQ(r.code, 2) << r.output;
    EXPECT_THAT(r.output, HasSubstr("finite"));
    EXPECT_FALSE(HasUnreadableNumber(r.output)) << r.output;
  }
  for (const std::string& args : {std::string("reproduce --radius-cap nan --print-config"),
                                  std::string("train --lr inf --data x.h5 --print-config"),
                                  "calibrate --eps nan --in " + std::string(ENDOCP_BINARY)}) {
    SCOPED_TRACE(args);
    const CommandResult r = Endocp(args);
    EXPECT_EQ(r.code, 2) << r.output;
    EXPECT_THAT(r.output, HasSubstr("finite"));
  }
  // Range messages: the bounds as written in the code's units, not 0.000000 or DBL_MAX.
  struct Range {
    std::string args, bound;
  };
  const Range ranges[] = {{"--start-jitter 4", "3.14159265"},
                          {"--goal-radius 0", "> 0"},
                          {"--episodes 0", "> 0"},
                          {"--collision-distance -1", ">= 0"},
                          {"--steer-max 2", "(0, 1.5707963267948966)"}};  // tan φ is finite
  for (const Range& c : ranges) {
    SCOPED_TRACE(c.args);
    const CommandResult r = Endocp("simulate " + c.args + " --print-config");
    EXPECT_EQ(r.code, 2) << r.output;
    EXPECT_THAT(r.output, HasSubstr(c.bound));
    EXPECT_FALSE(HasUnreadableNumber(r.output)) << r.output;
  }
}

// A UTF-8 byte order mark and CRLF line ends (an editor on Windows) are accepted, and the
// CR is not part of any value.
TEST(ConfigFile, BomAndCrlfAreAccepted) {
  TempDir dir;
  const CommandResult r = WithConfig(
      dir, "\xEF\xBB\xBF# saved on Windows\r\n[simulate]\r\nagents = 3\r\nout = \"x.h5\"\r\n"
           "q = [0.1,\r\n 0.2]\r\nhorizon = 2\r\nmodel = \"\"\"a\r\nb\"\"\"\r\n");
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_EQ(LineOf(r.output, "agents"), "agents = 3");
  EXPECT_EQ(LineOf(r.output, "out"), "out = \"x.h5\"");
  EXPECT_EQ(LineOf(r.output, "q"), "q = [0.1, 0.2]");
  EXPECT_EQ(LineOf(r.output, "model"), "model = \"a\\nb\"");
  std::string path;  // a lone CR is not a line end
  ExpectRefused(WithConfig(dir, "[simulate]\ragents = 3\n", &path), path, {"line 1"});
}

// A key set twice, or a section opened twice, is refused with both lines.
TEST(ConfigFile, DuplicateKeysAreRefused) {
  TempDir dir;
  std::string path;
  ExpectRefused(WithConfig(dir, "[simulate]\nagents = 3\n\nagents = 3\n", &path), path,
                {"line 4", "[simulate] agents", "duplicate", "line 2"});
  ExpectRefused(WithConfig(dir, "[simulate]\nagents = 3\n[simulate]\nseed = 2\n", &path), path,
                {"line 3", "[simulate]", "twice", "line 1"});
  ExpectRefused(WithConfig(dir, "simulate.agents = 3\n[simulate]\n", &path), path,
                {"line 2", "[simulate]", "line 1"});
  ExpectRefused(WithConfig(dir, "[simulate]\nagents = 3\n\"agents\" = 4\n", &path), path,
                {"line 3", "[simulate] agents", "duplicate", "line 2"});
  // In a section opened after another, and with a multi-line value before it.
  ExpectRefused(WithConfig(dir, "[train]\nepochs = 2\n[simulate]\nq = [\n0.1,\n]\nq = 0.2\n", &path),
                path, {"line 7", "[simulate] q", "duplicate", "line 4"});
}

// Arrays set list options as repeating the option on the command line does: over several
// lines, with a trailing comma, with either kind of string; one value needs no brackets,
// and [] is the default of a list whose default is empty.
TEST(ConfigFile, ArraysSetListOptions) {
  TempDir dir;
  const CommandResult file = WithConfig(dir,
                                        "[simulate]\n"
                                        "horizon = 3\n"
                                        "q = [\n  0.1,\n  2,\n  3e-1,\n]\n"
                                        "q-agent = [\"1=0.4\", '1=0.1,0.2,0.3']\n");
  const CommandResult args = Endocp("simulate --horizon 3 --q 0.1 2 0.3 --q-agent 1=0.4 "
                                    "--q-agent 1=0.1,0.2,0.3 --print-config");
  ASSERT_EQ(file.code, 0) << file.output;
  ASSERT_EQ(args.code, 0) << args.output;
  EXPECT_EQ(file.output, args.output);
  EXPECT_EQ(LineOf(file.output, "q"), "q = [0.1, 2.0, 0.3]");

  const CommandResult single = WithConfig(dir, "[simulate]\nq = 0.25\nq-agent = []\n");
  ASSERT_EQ(single.code, 0) << single.output;
  EXPECT_EQ(single.output, Endocp("simulate --q 0.25 --print-config").output);

  const CommandResult methods =
      WithConfig(dir, "[reproduce]\nmethods = [\"icp\", \"ncp\"]\n", nullptr, "--print-config",
                 "reproduce");
  ASSERT_EQ(methods.code, 0) << methods.output;
  EXPECT_EQ(LineOf(methods.output, "methods"), "methods = [\"icp\", \"ncp\"]");

  std::string path;
  ExpectRefused(WithConfig(dir, "[simulate]\nq = [[0.1]]\n", &path), path,
                {"line 2", "q", "an array of arrays"});
  ExpectRefused(WithConfig(dir, "[simulate]\nq = []\n", &path), path,
                {"line 2", "q", "at least one value"});
  ExpectRefused(WithConfig(dir, "[simulate]\nagents = [3]\n", &path), path,
                {"line 2", "agents", "an array"});
  ExpectRefused(WithConfig(dir, "[simulate]\nq = [0.1 0.2]\n", &path), path,
                {"line 2", "[simulate] q", "expected comma or closing ']'"});
}

// The rest of TOML's scalar syntax that a user may write: integers with '_', '+', hex,
// octal and binary; floats with exponents; dotted and quoted keys; empty files.
TEST(ConfigFile, OtherTomlFormsMeanWhatTheySay) {
  TempDir dir;
  const CommandResult file = WithConfig(dir,
                                        "simulate.agents = +3\n"
                                        "simulate . \"episodes\" = 1_000\n"
                                        "'simulate'.seed = 0xff\n"
                                        "simulate.set-id = 0o17\n"
                                        "simulate.fault-seed = 0b101\n"
                                        "simulate.max-time = 1.5e1\n"
                                        "simulate.goal-radius = 1_0.2_5\n"
                                        "simulate.diameter = 12\n");
  const CommandResult args = Endocp("simulate --agents 3 --episodes 1000 --seed 255 --set-id 15 "
                                    "--fault-seed 5 --max-time 15 --goal-radius 10.25 "
                                    "--diameter 12 --print-config");
  ASSERT_EQ(file.code, 0) << file.output;
  EXPECT_EQ(file.output, args.output);
  for (const char* empty : {"", "\n\n", "# nothing\n", "\xEF\xBB\xBF"}) {
    const CommandResult r = WithConfig(dir, empty);
    EXPECT_EQ(r.code, 0) << r.output;
    EXPECT_EQ(r.output, Endocp("simulate --print-config").output);
  }
  std::string path;
  for (const char* bad : {"01", "1__0", "0x", "1.", ".5", "1e", "0x1p3", "1979-05-27", "--1"}) {
    SCOPED_TRACE(bad);
    ExpectRefused(WithConfig(dir, std::string("[simulate]\nepisodes = ") + bad + "\n", &path),
                  path, {"line 2", "episodes"});
  }
  ExpectRefused(WithConfig(dir, "[[simulate]]\nagents = 3\n", &path), path,
                {"line 1", "[[simulate]]", "an array of tables"});
  ExpectRefused(WithConfig(dir, "[simulate]\nagents = {a = 1}\n", &path), path,
                {"line 2", "agents", "found an inline table"});
  ExpectRefused(WithConfig(dir, std::string("[simulate]\nagents = 3\0\n", 23), &path), path,
                {"line 2", "[simulate] agents", "\\u0000"});
  // TOML values endocp has no option for.
  ExpectRefused(WithConfig(dir, "[simulate]\nepisodes = 1979-05-27\n", &path), path,
                {"line 2", "[simulate] episodes = 1979-05-27", "expected an integer, found a date"});
}

// A path that is not UTF-8 cannot be written in TOML: from a file it is refused, naming the
// key; from the command line it is taken, and the line --print-config writes for it keeps
// its bytes (the provenance stays exact) and is refused in the same way when read back.
TEST(ConfigFile, NonUtf8PathsAreRefusedFromFilesNamingTheKey) {
  TempDir dir;
  std::string path;
  ExpectRefused(WithConfig(dir, "[simulate]\nagents = 3\nout = \"bytes \xff\xfe.h5\"\n", &path),
                path, {"line 3", "[simulate] out", "UTF-8", "command line"});
  ExpectRefused(WithConfig(dir, "[train]\nepochs = 2\n[simulate]\nmodel = 'm\xc3.h5'\n", &path),
                path, {"line 4", "[simulate] model", "UTF-8"});
  // A quoted key holding '=' and a dotted key: the key is still named.
  ExpectRefused(WithConfig(dir, "simulate.\"o=ut\" = \"\xff\"\n", &path), path,
                {"line 1", "[simulate] \"o=ut\"", "UTF-8"});
  const CommandResult cli = Endocp("simulate --out " + Q("bytes \xff\xfe.h5") + " --print-config");
  ASSERT_EQ(cli.code, 0) << cli.output;
  EXPECT_EQ(LineOf(cli.output, "out"), "out = \"bytes \xff\xfe.h5\"");
  ExpectRefused(WithConfig(dir, cli.output, &path), path, {"[simulate] out", "UTF-8"});
}

// A config is TOML that any TOML tool reads. The independent reader is Python's tomllib
// (TOML 1.0): it reads every config in configs/ and every --print-config output, and
// decodes each string endocp printed to the bytes that were given, and the largest seed
// to its value.
TEST(ConfigFile, ConfigsAndPrintedConfigsAreTomlThatPythonReads) {
  if (std::system("/usr/bin/python3 -c 'import tomllib' >/dev/null 2>&1") != 0)
    GTEST_SKIP() << "/usr/bin/python3 has no tomllib (Python 3.11)";
  Utf8TempDir dir;
  const std::string script = dir.File("read.py");
  std::ofstream(script) << "import sys, tomllib\n"
                           "with open(sys.argv[1], 'rb') as f:\n"
                           "    value = tomllib.load(f)\n"
                           "for key in sys.argv[2:]:\n"
                           "    value = value[key]\n"
                           "sys.stdout.buffer.write(str(value).encode('utf-8'))\n";
  auto python = [&](const std::string& file, const std::string& keys) {
    const std::string out = dir.File("python.out");
    const int status = std::system(("/usr/bin/python3 " + Q(script) + " " + Q(file) + " " + keys +
                                    " > " + Q(out) + " 2>&1").c_str());
    EXPECT_EQ(status, 0) << file << ": " << test::ReadFile(out);
    return test::ReadFile(out);
  };
  for (const auto& entry : std::filesystem::directory_iterator(ENDOCP_SOURCE_DIR "/configs"))
    python(entry.path().string(), "");
  auto printed = [&](const std::string& args) {
    const CommandResult r = Endocp(args + " --print-config");
    EXPECT_EQ(r.code, 0) << r.output;
    const std::string file = dir.File("printed.toml");
    std::ofstream(file, std::ios::binary) << r.output;
    return file;
  };
  for (const char* command : {"simulate", "reproduce", "train --data x.h5"}) {
    SCOPED_TRACE(command);
    python(printed(command), "");
  }
  for (const std::string& out : {std::string("tab\there.h5"), std::string("say \"hi\" \\ #.h5"),
                                 std::string("ctrl\x01\x1f\x7f.h5"), std::string("two\nlines\r.h5"),
                                 std::string("caf\xc3\xa9 \xf0\x9f\x98\x80.h5")}) {
    SCOPED_TRACE(out);
    EXPECT_EQ(python(printed("simulate --out " + Q(out)), "simulate out"), out);
  }
  EXPECT_EQ(python(printed("simulate --seed 9223372036854775807"), "simulate seed"),
            "9223372036854775807");
}

// A file too large to be a config (here an endless one) is refused instead of read into
// memory.
TEST(ConfigFile, EndlessFileIsRefused) {
  const CommandResult r = Endocp("simulate --config /dev/zero --print-config");
  EXPECT_EQ(r.code, 2) << r.output;
  EXPECT_THAT(r.output, HasSubstr("config file '/dev/zero'"));
  EXPECT_THAT(r.output, HasSubstr("MiB"));
}

}  // namespace
}  // namespace endocp
