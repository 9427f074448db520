// `endocp simulate --aci` as a user runs it: bad ACI options exit 2 naming the option, the
// summary reports ACI's radii, and the file does not depend on the thread count.
#include <sys/wait.h>

#include <array>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>

#include <gtest/gtest.h>

namespace {

struct Result {
  int code;
  std::string out;
};

Result Endocp(const std::string& args) {
  const std::string cmd = std::string(ENDOCP_BINARY) + " " + args + " 2>&1";
  FILE* p = popen(cmd.c_str(), "r");
  std::string out;
  std::array<char, 4096> buf;
  while (size_t got = fread(buf.data(), 1, buf.size(), p)) out.append(buf.data(), got);
  const int status = pclose(p);
  return {WIFEXITED(status) ? WEXITSTATUS(status) : -1, out};
}

std::string Bytes(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(f), {});
}

TEST(AciCli, BadOptionsExitTwoNamingTheOption) {
  const std::string dir = ::testing::TempDir();
  for (const auto& [args, name] :
       {std::pair{"--aci-window 0", "--aci-window"}, std::pair{"--aci-eta 0", "--aci-eta"},
        std::pair{"--aci-epsilon 1", "--aci-epsilon"}, std::pair{"--aci-cap -1", "--aci-cap"}}) {
    const Result r = Endocp(std::string("simulate --aci --episodes 2 --no-progress ") + args +
                            " --out " + dir + "aci_bad.h5");
    EXPECT_EQ(r.code, 2) << args << "\n" << r.out;
    EXPECT_NE(r.out.find(name), std::string::npos) << r.out;
    EXPECT_FALSE(std::filesystem::exists(dir + "aci_bad.h5"));
  }
}

TEST(AciCli, SummaryReportsTheRadiiAndThreadsDoNotChangeTheFile) {
  const std::string dir = ::testing::TempDir();
  std::string files[2];
  for (int threads : {1, 2}) {
    files[threads - 1] = dir + "aci_" + std::to_string(threads) + ".h5";
    const Result r = Endocp("simulate --aci --aci-window 20 --aci-cap 2 --episodes 6 --seed 4 "
                            "--no-progress --threads " + std::to_string(threads) + " --out " +
                            files[threads - 1]);
    ASSERT_EQ(r.code, 0) << r.out;
    EXPECT_NE(r.out.find("aci mean radius"), std::string::npos) << r.out;
    EXPECT_NE(r.out.find("aci step misses"), std::string::npos) << r.out;
  }
  EXPECT_EQ(Bytes(files[0]), Bytes(files[1]));
  const Result json = Endocp("simulate --aci --aci-window 20 --aci-cap 2 --episodes 6 --seed 4 "
                             "--no-progress --json --out " + dir + "aci_json.h5");
  ASSERT_EQ(json.code, 0) << json.out;
  EXPECT_NE(json.out.find("\"aci_step_miss_rate\""), std::string::npos) << json.out;
  const Result fixed = Endocp("simulate --q 0 --episodes 6 --seed 4 --no-progress --out " + dir +
                              "aci_off.h5");
  ASSERT_EQ(fixed.code, 0) << fixed.out;
  EXPECT_NE(Bytes(files[0]), Bytes(dir + "aci_off.h5")) << "ACI's radii change the episodes";
}

}  // namespace
