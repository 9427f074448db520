// Peak memory of `endocp simulate` must not grow with the episode count: records are
// pooled, the writer streams chunk by chunk, and the metrics are running sums. The test
// runs the program as a child process twice, with 8x more episodes the second time, and
// compares the children's peak resident set sizes (ru_maxrss from wait4).
#include <fcntl.h>
#include <sys/resource.h>
#include <sys/types.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "common/stopwatch.h"

// Sanitizer allocators keep freed memory in quarantine and add shadow memory, so RSS
// says nothing about the program there. -fsanitize=address / thread define these.
#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
#define ENDOCP_MEMORY_TEST_SANITIZED 1
#elif defined(__has_feature)
#if __has_feature(address_sanitizer) || __has_feature(thread_sanitizer) || \
    __has_feature(memory_sanitizer)
#define ENDOCP_MEMORY_TEST_SANITIZED 1
#endif
#endif

namespace {

namespace fs = std::filesystem;

struct ChildRun {
  int exit_code = -1;   // 128 + signal when killed
  long max_rss_kb = 0;  // ru_maxrss: kilobytes on Linux
  double wall_s = 0;
  std::string output;   // stdout and stderr
};

// Runs ENDOCP_BINARY with `args`, output to `log`, and waits for it with wait4().
ChildRun RunEndocp(const std::vector<std::string>& args, const std::string& log) {
  std::vector<std::string> all = {ENDOCP_BINARY};
  all.insert(all.end(), args.begin(), args.end());
  std::vector<char*> argv;
  for (std::string& a : all) argv.push_back(a.data());
  argv.push_back(nullptr);

  ChildRun r;
  const endocp::Stopwatch clock;
  const pid_t pid = fork();
  if (pid < 0) {
    ADD_FAILURE() << "fork: " << std::strerror(errno);
    return r;
  }
  if (pid == 0) {  // only async-signal-safe calls until exec
    const int fd = open(log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    if (fd >= 0) {
      dup2(fd, STDOUT_FILENO);
      dup2(fd, STDERR_FILENO);
      close(fd);
    }
    execv(argv[0], argv.data());
    _exit(127);
  }
  int status = 0;
  rusage usage{};
  pid_t got;
  do {
    got = wait4(pid, &status, 0, &usage);
  } while (got < 0 && errno == EINTR);
  r.wall_s = clock.Seconds();
  if (got != pid) {
    ADD_FAILURE() << "wait4: " << std::strerror(errno);
    return r;
  }
  r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
  r.max_rss_kb = usage.ru_maxrss;
  std::ifstream in(log);
  std::stringstream ss;
  ss << in.rdbuf();
  r.output = ss.str();
  return r;
}

constexpr int kUnit = 10;  // checkpoint unit [episodes]: many units, so a per-unit leak shows

class Memory : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("endocp_memory_" + std::to_string(getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  std::string Path(const std::string& name) const { return (dir_ / name).string(); }

  ChildRun Simulate(int episodes) {
    const std::string n = std::to_string(episodes);
    ChildRun r = RunEndocp({"simulate", "--episodes", n, "--threads", "2", "--checkpoint-episodes",
                            std::to_string(kUnit), "--no-progress", "--out", Path("run_" + n + ".h5")},
                           Path("run_" + n + ".log"));
    // The file is checked only for existence; the other tests check its contents.
    EXPECT_EQ(r.exit_code, 0) << "endocp simulate --episodes " << n << ":\n" << r.output;
    EXPECT_TRUE(fs::exists(Path("run_" + n + ".h5")));
    fs::remove(Path("run_" + n + ".h5"));
    return r;
  }
  fs::path dir_;
};

TEST_F(Memory, SimulatePeakRssDoesNotGrowWithTheEpisodeCount) {
#ifdef ENDOCP_MEMORY_TEST_SANITIZED
  GTEST_SKIP() << "sanitizer allocators distort RSS";
#else
  constexpr int kSmall = 500, kLarge = 4000;
  const ChildRun small = Simulate(kSmall);
  const ChildRun large = Simulate(kLarge);
  ASSERT_EQ(small.exit_code, 0);
  ASSERT_EQ(large.exit_code, 0);
  ASSERT_GT(small.max_rss_kb, 0);

  RecordProperty("max_rss_kb_" + std::to_string(kSmall), std::to_string(small.max_rss_kb));
  RecordProperty("max_rss_kb_" + std::to_string(kLarge), std::to_string(large.max_rss_kb));
  std::printf("peak RSS: %ld kB at %d episodes (%.1f s), %ld kB at %d episodes (%.1f s)\n",
              small.max_rss_kb, kSmall, small.wall_s, large.max_rss_kb, kLarge, large.wall_s);

  // Measured growth from 500 to 4000 episodes: 3.7-6.5 MB (47.8 -> 51.5 MB with 6 x
  // threads + 1 slots; 38.5 -> 45.0 MB with 4 x threads + 1, as at ada84ea give or take
  // the small run's 2.6 MB of variation), and about 2-3 MB more per doubling beyond:
  // HDF5's chunk indexes and metadata cache, which grow with the file. A leak of one
  // record per checkpoint unit (301 rows x 2 agents, about 130 kB, 350 more units of 10
  // episodes) adds about 45 MB, so 12 MB separates the two.
  const long allowed_kb = 12L * 1024;
  EXPECT_LE(large.max_rss_kb - small.max_rss_kb, allowed_kb)
      << "peak RSS " << small.max_rss_kb << " kB at " << kSmall << " episodes but "
      << large.max_rss_kb << " kB at " << kLarge << " episodes (allowed growth "
      << allowed_kb << " kB)";
#endif
}

}  // namespace
