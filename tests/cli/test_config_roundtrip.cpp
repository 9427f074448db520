// Every config key means what its option means. For each command, the keys come from the
// registry itself (what --print-config lists) and must be exactly the options --help
// lists, so a new option is covered without editing this file and an option that is not
// a config key fails. Each key is set to a value other than the one in force, once on the
// command line and once in a --config file; both must give the same effective
// configuration, that configuration must show the value, and where the command's result
// is cheap to make (simulate and train: the output file; calibrate: what it prints) the
// results must be byte-identical too. The command line is the independent reference: no
// TOML code reads it.
#include <hdf5.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "tests/scratch.h"

namespace {

using namespace endocp::test;  // CommandResult, Endocp, ReadFile, ScratchDirTest
namespace fs = std::filesystem;

// (option, value) pairs; a flag has the value "".
using Options = std::vector<std::pair<std::string, std::string>>;

std::string Quote(const std::string& s) { return "'" + s + "'"; }

std::string Args(const Options& options) {
  std::string args;
  for (const auto& [name, value] : options) args += " " + name + (value.empty() ? "" : " " + Quote(value));
  return args;
}

// `options` without --key.
Options Without(Options options, const std::string& key) {
  options.erase(std::remove_if(options.begin(), options.end(),
                               [&](const auto& o) { return o.first == "--" + key; }),
                options.end());
  return options;
}

// `base` with each option of `changes` replacing the one of the same name, or added.
Options With(Options base, const Options& changes) {
  for (const auto& c : changes) {
    bool found = false;
    for (auto& o : base)
      if (o.first == c.first) o.second = c.second, found = true;
    if (!found) base.push_back(c);
  }
  return base;
}

// "key = value" lines of a --print-config output (a commented empty list counts).
std::map<std::string, std::string> Keys(const std::string& printed) {
  std::map<std::string, std::string> keys;
  std::istringstream in(printed);
  for (std::string line; std::getline(in, line);) {
    if (line.rfind("# ", 0) == 0) line = line.substr(2);
    const size_t eq = line.find(" = ");
    if (eq != std::string::npos) keys[line.substr(0, eq)] = line.substr(eq + 3);
  }
  return keys;
}

// The long options `--help` lists, without --help, --version and --print-config.
std::set<std::string> HelpOptions(const std::string& help) {
  std::set<std::string> names;
  std::istringstream in(help);
  for (std::string line; std::getline(in, line);) {
    const size_t first = line.find_first_not_of(' ');
    if (first == std::string::npos || first > 4) continue;  // option lines are indented 2
    const size_t dashes = line.find("--", first);
    if (dashes == std::string::npos || (dashes != first && line[first] != '-')) continue;
    const size_t end = line.find_first_of(" =\t", dashes);
    const std::string name = line.substr(dashes + 2, end == std::string::npos ? end : end - dashes - 2);
    if (name != "help" && name != "version" && name != "print-config") names.insert(name);
  }
  return names;
}

// A TOML value as command-line arguments for --key: a list is the option repeated, a string
// loses its quotes, a flag is given or not.
std::string CliForm(const std::string& key, const std::string& toml) {
  if (toml == "true") return " --" + key;
  std::vector<std::string> items;
  std::string body = toml;
  if (!body.empty() && body.front() == '[') {
    body = body.substr(1, body.size() - 2);
    std::stringstream ss(body);
    for (std::string item; std::getline(ss, item, ',');) {
      item.erase(0, item.find_first_not_of(' '));
      items.push_back(item);
    }
  } else {
    items.push_back(body);
  }
  std::string args;
  for (std::string item : items) {
    if (!item.empty() && item.front() == '"') item = item.substr(1, item.size() - 2);
    args += " --" + key + " " + Quote(item);
  }
  return args;
}

std::string Number(double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.17g", v);
  std::string s = buf;
  if (s.find_first_of(".e") == std::string::npos) s += ".0";
  return s;
}

// Values to try for a key whose value in force is `toml`, most natural first; empty for a
// string, which needs a value from the command's table.
std::vector<std::string> Candidates(const std::string& toml) {
  if (toml == "true" || toml == "false") return {"true"};
  if (toml.empty() || toml.front() == '"') return {};
  if (toml.front() == '[') {
    const std::string first = toml.substr(1, toml.find_first_of(",]") - 1);
    if (first.empty() || first.front() == '"') return {};
    std::vector<std::string> lists;
    for (const std::string& c : Candidates(first)) lists.push_back("[" + c + "]");
    return lists;
  }
  const bool integer = toml.find_first_of(".eE") == std::string::npos;
  const double v = std::stod(toml);
  std::vector<std::string> out;
  if (integer) {
    const long long i = std::stoll(toml);
    for (long long c : {i + 1, i - 1, i + 2, 2 * i, i + 10}) out.push_back(std::to_string(c));
  } else {
    for (double c : {0.9 * v, 1.1 * v, v + 0.5, v + 1, v + 5, v + 12})
      if (c != v) out.push_back(Number(c));
  }
  return out;
}

// How a command's result is compared, besides its configuration.
enum class Result { kPrintConfigOnly, kOutputFile, kStdout };

struct Command {
  std::string name;
  Options base;                                 // arguments of every run (--out among them)
  Result result;
  std::map<std::string, std::string> values;    // TOML values for keys Candidates cannot make
  std::map<std::string, Options> also;          // further options a key's value needs
};

class ConfigRoundTrip : public ScratchDirTest {
 protected:
  void Check(const Command& c) {
    const CommandResult in_force = Endocp(c.name + Args(c.base) + " --print-config");
    ASSERT_EQ(in_force.code, 0) << in_force.output;
    in_force_ = in_force.output;
    const std::map<std::string, std::string> keys = Keys(in_force.output);
    const CommandResult help = Endocp(c.name + " --help");
    std::set<std::string> key_names;
    for (const auto& k : keys) key_names.insert(k.first);
    EXPECT_EQ(HelpOptions(help.output), key_names)
        << c.name << ": every option must be a config key (ConfigRegistry), and only they";
    for (const auto& [key, value] : keys) CheckKey(c, key, value);
  }

  void CheckKey(const Command& c, const std::string& key, const std::string& in_force) {
    SCOPED_TRACE(c.name + " " + key);
    const auto also = c.also.find(key);
    const Options rest = With(Without(c.base, key), also == c.also.end() ? Options{} : also->second);
    const bool changed = also != c.also.end() || Without(c.base, key).size() != c.base.size();
    const std::string without =
        changed ? Endocp(c.name + Args(rest) + " --print-config").output : in_force_;
    std::vector<std::string> tries = Candidates(in_force);
    if (c.values.count(key)) tries = {c.values.at(key)};
    ASSERT_FALSE(tries.empty()) << "add a value for '" << key << "' to the " << c.name
                                << " table of this test";
    std::string value;
    CommandResult cli;
    for (const std::string& t : tries) {
      cli = Endocp(c.name + Args(rest) + CliForm(key, t) + " --print-config");
      if (cli.code == 0 && Keys(cli.output)[key] != Keys(without)[key]) {
        value = t;
        break;
      }
    }
    ASSERT_FALSE(value.empty()) << "no value tried for '" << key << "' is accepted and differs "
                                << "from the one in force; add one to the table:\n" << cli.output;
    const std::string config = Path("config.toml");
    std::ofstream(config, std::ios::binary) << "[" << c.name << "]\n" << key << " = " << value << "\n";
    const CommandResult file = Endocp(c.name + Args(rest) + " --config " + Quote(config) + " --print-config");
    ASSERT_EQ(file.code, 0) << file.output;
    EXPECT_EQ(file.output, cli.output) << key << " = " << value;
    if (c.result == Result::kPrintConfigOnly) return;

    const std::string out = key == "out" ? value.substr(1, value.size() - 2) : OutOf(rest);
    const auto run = [&](const std::string& args) {
      const CommandResult r = Endocp(c.name + Args(rest) + args);
      EXPECT_EQ(r.code, 0) << args << ":\n" << r.output;
      std::string result = c.result == Result::kStdout ? r.output : ReadFile(out);
      fs::remove(out);
      return result;
    };
    const std::string from_cli = run(CliForm(key, value));
    const std::string from_file = run(" --config " + Quote(config));
    EXPECT_FALSE(from_cli.empty());
    EXPECT_TRUE(from_cli == from_file) << key << " = " << value << ": the results differ";
  }

  std::string in_force_;  // --print-config of the command's base arguments

  static std::string OutOf(const Options& options) {
    for (const auto& o : options)
      if (o.first == "--out") return o.second;
    return "";
  }

  // A small simulate file, and the same episodes copied into group /g of another file.
  void MakeData(const std::string& path, int seed, const std::string& grouped = "") {
    const CommandResult r = Endocp("simulate --episodes 8 --no-progress --seed " +
                                   std::to_string(seed) + " --out " + Quote(path));
    ASSERT_EQ(r.code, 0) << r.output;
    if (grouped.empty()) return;
    const hid_t src = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
    const hid_t dst = H5Fcreate(grouped.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
    ASSERT_GE(src, 0);
    ASSERT_GE(dst, 0);
    EXPECT_GE(H5Ocopy(src, "/", dst, "g", H5P_DEFAULT, H5P_DEFAULT), 0);
    H5Fclose(dst);
    H5Fclose(src);
  }
};

TEST_F(ConfigRoundTrip, SimulateKeysGiveTheSameOutputFileAsTheirOptions) {
  ASSERT_NO_FATAL_FAILURE(MakeData(Path("data.h5"), 3));
  const std::string model = Path("model.h5");
  const CommandResult trained = Endocp("train --data " + Path("data.h5") +
                                       " --epochs 1 --hidden 4 --layers 1 --no-progress --out " + model);
  ASSERT_EQ(trained.code, 0) << trained.output;
  Command c{"simulate",
            {{"--episodes", "2"}, {"--max-time", "4"}, {"--threads", "1"}, {"--no-progress", ""},
             {"--out", Path("out.h5")}},
            Result::kOutputFile,
            {{"solver", "\"ipopt\""},
             {"predictor", "\"lstm\""},
             {"model", "\"" + model + "\""},
             {"q-agent", "[\"1=0.3\"]"},
             {"on-collision", "\"continue\""},
             {"episode-range", "\"1:2\""},
             {"out", "\"" + Path("other.h5") + "\""}},
            {{"predictor", {{"--model", model}}},
             {"model", {{"--predictor", "lstm"}}},
             {"solver", {{"--max-time", "0.5"}}}}};
  Check(c);
}

TEST_F(ConfigRoundTrip, TrainKeysGiveTheSameModelFileAsTheirOptions) {
  ASSERT_NO_FATAL_FAILURE(MakeData(Path("data.h5"), 3, Path("grouped.h5")));
  ASSERT_NO_FATAL_FAILURE(MakeData(Path("other.h5"), 4));
  Command c{"train",
            {{"--data", Path("data.h5")}, {"--epochs", "1"}, {"--hidden", "4"}, {"--layers", "1"},
             {"--threads", "1"}, {"--no-progress", ""}, {"--out", Path("model.h5")}},
            Result::kOutputFile,
            {{"data", "\"" + Path("other.h5") + "\""},
             {"group", "[\"/g\"]"},
             {"episodes", "\"0:6\""},
             {"test-episodes", "\"6:\""},
             {"out", "\"" + Path("other_model.h5") + "\""}},
            {{"test-episodes", {{"--episodes", "0:6"}}}, {"group", {{"--data", Path("grouped.h5")}}}}};
  Check(c);
}

TEST_F(ConfigRoundTrip, CalibrateKeysPrintTheSameRadiiAsTheirOptions) {
  ASSERT_NO_FATAL_FAILURE(MakeData(Path("data.h5"), 3, Path("grouped.h5")));
  ASSERT_NO_FATAL_FAILURE(MakeData(Path("other.h5"), 4));
  Command c{"calibrate",
            {{"--in", Path("data.h5")}, {"--eps", "0.4"}, {"--delta", "0.3"}},
            Result::kStdout,
            {{"in", "\"" + Path("other.h5") + "\""}, {"group", "\"/g\""}, {"score", "\"joint\""},
             {"rank", "\"marginal\""}},
            {{"group", {{"--in", Path("grouped.h5")}}}, {"quiet", {{"--json", ""}}}}};
  Check(c);
}

TEST_F(ConfigRoundTrip, ReproduceKeysGiveTheSameConfigurationAsTheirOptions) {
  Command c{"reproduce",
            {},
            Result::kPrintConfigOnly,
            {{"solver", "\"ipopt\""},
             {"score", "\"joint\""},
             {"rank", "\"marginal\""},
             {"stop-rule", "\"q\""},
             {"iscp-first-calibration", "\"interactive\""},
             {"on-collision", "\"continue\""},
             {"methods", "[\"ncp\", \"aci\"]"},
             {"aci-eta", "0.1"},
             {"aci-window", "12"},
             {"aci-cap", "1.5"},
             {"seeds", "[\"2-3\"]"},
             {"gamma-study", "[0.2, 0.9]"},
             {"out", "\"x.h5\""},
             {"report-dir", "\"figures\""},
             {"python", "\"/usr/bin/python3\""}},
            {}};
  Check(c);
}

TEST_F(ConfigRoundTrip, BenchKeysGiveTheSameConfigurationAsTheirOptions) {
  Command c{"bench",
            {},
            Result::kPrintConfigOnly,
            {{"solvers", "[\"native\"]"}, {"scratch", "\"/var/tmp\""}},
            {}};
  Check(c);
}

}  // namespace
