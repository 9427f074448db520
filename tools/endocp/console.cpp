#include "tools/endocp/console.h"

#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <iostream>

namespace endocp::cli {

void WriteStderr(const std::string& text) noexcept {
  // Straight to the descriptor: stderr is unbuffered, and a failed write must leave no
  // error state behind that a later fflush would report.
  size_t done = 0;
  while (done < text.size()) {
    const ssize_t n = write(STDERR_FILENO, text.data() + done, text.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) return;
    done += static_cast<size_t>(n);
  }
}

void Warn(const std::string& text) noexcept {
  try {
    WriteStderr("endocp: warning: " + text + "\n");
  } catch (...) {
  }
}

bool StdoutWritten(std::string* why) {
  std::cout.flush();
  const bool cout_ok = static_cast<bool>(std::cout);
  errno = 0;
  const bool file_ok = std::fflush(stdout) == 0 && std::ferror(stdout) == 0;
  if (cout_ok && file_ok) return true;
  if (why != nullptr) *why = errno != 0 ? std::strerror(errno) : "the write failed";
  return false;
}

}  // namespace endocp::cli
