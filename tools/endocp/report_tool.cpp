// Finding the report tool beside the binary and the Python that runs it (report_tool.h).
#include "tools/endocp/report_tool.h"

#include <fcntl.h>
#include <spawn.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <climits>
#include <cstdlib>

#include <fmt/format.h>

extern char** environ;

// The data directory relative to the binary's directory, from GNUInstallDirs
// (tools/CMakeLists.txt); the build tree stages the files at the same place.
#ifndef ENDOCP_DATA_RELDIR
#define ENDOCP_DATA_RELDIR "../share/endocp"
#endif

namespace endocp::cli {
namespace {

bool IsExecutableFile(const std::string& path) {
  struct stat st {};
  return stat(path.c_str(), &st) == 0 && S_ISREG(st.st_mode) && access(path.c_str(), X_OK) == 0;
}

// `name` on the colon-separated `path`; empty when no directory has it executable.
std::string SearchPath(const std::string& name, const char* path) {
  const std::string dirs = path ? path : "";
  size_t begin = 0;
  while (begin <= dirs.size()) {
    size_t end = dirs.find(':', begin);
    if (end == std::string::npos) end = dirs.size();
    const std::string dir = end > begin ? dirs.substr(begin, end - begin) : ".";
    const std::string candidate = dir + "/" + name;
    if (IsExecutableFile(candidate)) return candidate;
    begin = end + 1;
  }
  return {};
}

PythonChoice Resolve(const std::string& name, const char* source, const char* path) {
  PythonChoice c;
  c.source = source;
  if (name.find('/') != std::string::npos) {
    if (IsExecutableFile(name)) c.path = name;
    else c.error = fmt::format("{} '{}' is not an executable file", source, name);
  } else {
    c.path = SearchPath(name, path);
    if (c.path.empty()) c.error = fmt::format("{} '{}' is not on PATH", source, name);
  }
  return c;
}

}  // namespace

std::string FindDataFile(const std::string& relative) {
  char exe[PATH_MAX];
  const ssize_t n = readlink("/proc/self/exe", exe, sizeof exe - 1);
  if (n <= 0) return {};
  std::string dir(exe, static_cast<size_t>(n));
  dir.resize(dir.rfind('/') + 1);
  const std::string candidate = dir + ENDOCP_DATA_RELDIR "/" + relative;
  char resolved[PATH_MAX];
  if (access(candidate.c_str(), R_OK) != 0 || realpath(candidate.c_str(), resolved) == nullptr)
    return {};
  return resolved;
}

PythonChoice FindPython(const std::string& flag, const char* env, const char* path) {
  if (!flag.empty()) return Resolve(flag, "--python", path);
  if (env != nullptr && *env != '\0') return Resolve(env, "ENDOCP_PYTHON", path);
  PythonChoice c = Resolve("python3", "PATH", path);
  if (c.path.empty()) c.error = "no python3 on PATH (choose one with --python or ENDOCP_PYTHON)";
  return c;
}

std::string MissingReportModule(const std::string& python) {
  for (const char* module : {"h5py", "numpy", "matplotlib"}) {
    if (RunProgram({python, "-c", std::string("import ") + module}, true) != 0) return module;
  }
  return {};
}

PythonChoice FindReportPython(const std::string& flag, const char* env, const char* path,
                              const std::string& fallback) {
  PythonChoice c = FindPython(flag, env, path);
  if (!c.path.empty()) c.missing = MissingReportModule(c.path);
  // --python or ENDOCP_PYTHON is the user's choice; python3 on PATH that has every module
  // needs no other.
  if (c.source != "PATH" || (!c.path.empty() && c.missing.empty())) return c;
  if (fallback.empty() || fallback == c.path || !IsExecutableFile(fallback) ||
      !MissingReportModule(fallback).empty())
    return c;
  PythonChoice f;
  f.path = fallback;
  f.fallback = true;
  f.source = c.path.empty() ? fmt::format("{}, as there is no python3 on PATH", fallback)
                            : fmt::format("{}, as python3 on PATH ({}) cannot import {}",
                                          fallback, c.path, c.missing);
  return f;
}

int RunProgram(const std::vector<std::string>& args, bool quiet) {
  std::vector<std::string> copy = args;
  std::vector<char*> argv;
  for (std::string& a : copy) argv.push_back(a.data());
  argv.push_back(nullptr);
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  if (quiet) {
    posix_spawn_file_actions_addopen(&actions, STDOUT_FILENO, "/dev/null", O_WRONLY, 0);
    posix_spawn_file_actions_adddup2(&actions, STDOUT_FILENO, STDERR_FILENO);
  }
  pid_t pid = 0;
  const int spawned = posix_spawn(&pid, argv[0], &actions, nullptr, argv.data(), environ);
  posix_spawn_file_actions_destroy(&actions);
  if (spawned != 0) return -1;
  int status = 0;
  while (waitpid(pid, &status, 0) < 0) {
    if (errno != EINTR) return -1;
  }
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

}  // namespace endocp::cli
