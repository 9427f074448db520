// Test helpers shared across tests/<lib>/ folders: a scratch directory whose name is not
// valid UTF-8 (so every path a test uses also checks that), and running the endocp
// program (ENDOCP_BINARY, defined for every test program by tests/CMakeLists.txt).
#pragma once

#include <stdlib.h>
#include <sys/wait.h>

#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include <gtest/gtest.h>

namespace endocp::test {

// Created under the test temporary directory, removed with everything in it.
class NonUtf8TempDir {
 public:
  explicit NonUtf8TempDir(const std::string& prefix) {
    std::string pattern = ::testing::TempDir() + prefix + "_\xff\xfe_XXXXXX";
    EXPECT_NE(mkdtemp(pattern.data()), nullptr) << "mkdtemp " << pattern;
    path_ = pattern;
  }
  ~NonUtf8TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  NonUtf8TempDir(const NonUtf8TempDir&) = delete;
  NonUtf8TempDir& operator=(const NonUtf8TempDir&) = delete;
  const std::string& path() const { return path_; }
  std::string File(const std::string& name) const { return path_ + "/" + name; }

 private:
  std::string path_;
};

// The whole file, bytes as they are ("" if it cannot be read).
inline std::string ReadFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream out;
  out << in.rdbuf();
  return out.str();
}

// A fixture whose every test gets an empty directory of its own (named after the test
// and the process, so parallel test programs never share one), removed afterwards.
class ScratchDirTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = std::filesystem::temp_directory_path() /
           ("endocp_" + std::to_string(getpid()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->test_suite_name() + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    std::filesystem::remove_all(dir_);
    std::filesystem::create_directories(dir_);
  }
  void TearDown() override { std::filesystem::remove_all(dir_); }
  std::string Path(const std::string& name) const { return (dir_ / name).string(); }
  std::filesystem::path dir_;
};

struct CommandResult {
  int code = -1;       // exit status, or 128 + signal
  std::string output;  // stdout and stderr
};

// Runs `command` through the shell (quote arguments yourself), stdout and stderr together.
inline CommandResult Run(const std::string& command) {
  const std::string cmd = command + " 2>&1";
  CommandResult r;
  FILE* p = popen(cmd.c_str(), "r");
  if (p == nullptr) return r;
  char buf[4096];
  size_t got;
  while ((got = fread(buf, 1, sizeof buf, p)) > 0) r.output.append(buf, got);
  const int status = pclose(p);
  r.code = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
  return r;
}

#ifdef ENDOCP_BINARY
// Runs `endocp <args>` through the shell (quote arguments yourself).
inline CommandResult Endocp(const std::string& args) {
  return Run(std::string(ENDOCP_BINARY) + " " + args);
}
#endif

}  // namespace endocp::test
