// main() of the fuzz_corpus_<target> programs: runs the target's LLVMFuzzerTestOneInput
// on every file of the directories (or files) given, in name order, as a libFuzzer binary
// does with a corpus, so the committed seed corpus runs in the normal ctest suite with any
// compiler. Each input runs in a forked child, so one finding (an abort, fuzz_common.h)
// does not hide the others: the runner lists every failing input and exits 1.
//
// Limits, so a regression fails instead of taking the machine down: each input gets
// --timeout seconds (default 20), and outside AddressSanitizer builds the address space is
// capped at 2 GiB, so an allocation the file made unbounded becomes std::bad_alloc, which
// the targets report as a finding. --no-fork runs everything in this process (for gdb).
#include <signal.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

#include "common/stopwatch.h"
#include "tests/fuzz/fuzz_common.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size);

namespace {

constexpr bool kAsan = endocp::fuzz::kAsanBuild;

char g_current[4096] = "";  // the input being run, for the signal handler

void OnFatalSignal(int sig) {
  const char* what = sig == SIGALRM ? "timeout" : strsignal(sig);
  char line[4300];
  const int len = std::snprintf(line, sizeof(line), "\nfuzz corpus runner: %s while running %s\n",
                                what, g_current);
  if (len > 0) {
    ssize_t ignored = write(STDERR_FILENO, line, static_cast<size_t>(std::min<int>(len, sizeof(line) - 1)));
    (void)ignored;
  }
  if (sig == SIGALRM) {
    signal(SIGABRT, SIG_DFL);
    abort();
  }
  raise(sig);  // SA_RESETHAND restored the default action
}

void RunOne(const std::filesystem::path& path, unsigned timeout_s) {
  std::snprintf(g_current, sizeof(g_current), "%s", path.c_str());
  std::ifstream in(path, std::ios::binary);
  const std::vector<char> bytes((std::istreambuf_iterator<char>(in)),
                                std::istreambuf_iterator<char>());
  if (std::getenv("ENDOCP_FUZZ_VERBOSE") != nullptr)
    std::fprintf(stderr, "%s\n", path.filename().c_str());
  alarm(timeout_s);
  LLVMFuzzerTestOneInput(reinterpret_cast<const uint8_t*>(bytes.data()), bytes.size());
  alarm(0);
}

}  // namespace

int main(int argc, char** argv) {
  unsigned timeout_s = 20;
  bool fork_each = true;
  std::vector<std::filesystem::path> inputs;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a.rfind("--timeout=", 0) == 0) {
      timeout_s = static_cast<unsigned>(std::strtoul(a.c_str() + 10, nullptr, 10));
      continue;
    }
    if (a == "--no-fork") {
      fork_each = false;
      continue;
    }
    std::error_code ec;
    if (std::filesystem::is_directory(a, ec)) {
      for (const auto& entry : std::filesystem::directory_iterator(a)) {
        if (entry.is_regular_file()) inputs.push_back(entry.path());
      }
    } else {
      inputs.emplace_back(a);
    }
  }
  std::sort(inputs.begin(), inputs.end());
  if (inputs.empty()) {
    std::fprintf(stderr, "usage: %s [--timeout=S] [--no-fork] CORPUS_DIR|FILE...\n  (no input found)\n",
                 argv[0]);
    return 2;
  }
  if (!kAsan) {
    rlimit as{};
    as.rlim_cur = as.rlim_max = rlim_t{2} << 30;
    setrlimit(RLIMIT_AS, &as);
  }
  // The handler runs on its own stack, so a stack overflow is reported too.
  static char alt_stack[1 << 16];
  stack_t ss{};
  ss.ss_sp = alt_stack;
  ss.ss_size = sizeof(alt_stack);
  sigaltstack(&ss, nullptr);
  for (int sig : {SIGABRT, SIGSEGV, SIGBUS, SIGFPE, SIGILL, SIGALRM}) {
    struct sigaction sa {};
    sa.sa_handler = OnFatalSignal;
    sa.sa_flags = SA_ONSTACK | SA_RESETHAND;
    sigemptyset(&sa.sa_mask);
    sigaction(sig, &sa, nullptr);
  }

  const endocp::Stopwatch clock;
  std::vector<std::string> failed;
  if (!fork_each) {
    for (const auto& path : inputs) RunOne(path, timeout_s);
  } else {
    // One child runs the inputs in order and reports each index before running it; when it
    // dies, the last index reported is the failing input and a new child resumes after it.
    size_t next = 0;
    while (next < inputs.size()) {
      int fds[2];
      if (pipe(fds) != 0) return 2;
      std::fflush(nullptr);
      const pid_t pid = fork();
      if (pid == 0) {
        close(fds[0]);
        for (size_t i = next; i < inputs.size(); ++i) {
          const uint64_t index = i;
          ssize_t ignored = write(fds[1], &index, sizeof(index));
          (void)ignored;
          RunOne(inputs[i], timeout_s);
        }
        std::fflush(nullptr);
        _exit(0);
      }
      close(fds[1]);
      uint64_t index = 0, last = next;
      bool started = false;
      while (read(fds[0], &index, sizeof(index)) == static_cast<ssize_t>(sizeof(index))) {
        last = index;
        started = true;
      }
      close(fds[0]);
      int status = 0;
      waitpid(pid, &status, 0);
      if (WIFEXITED(status) && WEXITSTATUS(status) == 0) break;
      if (!started) return 2;
      failed.push_back(inputs[last].filename().string() +
                       (WIFSIGNALED(status) ? std::string(" (") + strsignal(WTERMSIG(status)) + ")"
                                            : " (exit " + std::to_string(WEXITSTATUS(status)) + ")"));
      next = static_cast<size_t>(last) + 1;
    }
  }
  const double total = clock.Seconds();
  std::printf("%zu inputs in %.2f s\n", inputs.size(), total);
  if (failed.empty()) return 0;
  std::printf("%zu failing inputs (findings; see docs/fuzzing.md):\n", failed.size());
  for (const std::string& f : failed) std::printf("  %s\n", f.c_str());
  return 1;
}
