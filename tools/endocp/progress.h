// Progress display for long runs: a single self-updating line on a terminal, periodic
// log lines otherwise (so CI logs and nohup files stay readable).
#pragma once

#include <cstdint>
#include <cstdio>
#include <string>

#include "common/stopwatch.h"

namespace endocp::cli {

class Progress {
 public:
  // label: what is counted ("episodes"); enabled=false prints nothing.
  Progress(std::string label, int64_t total, bool enabled);
  // Safe to call often; prints at most every 0.2 s on a TTY, every 10 s otherwise.
  void Update(int64_t done, const std::string& extra = "");
  void Finish();

 private:
  std::string label_;
  int64_t total_;
  bool enabled_;
  bool tty_;
  bool printed_ = false;
  Stopwatch since_start_;
  Stopwatch since_print_;
};

}  // namespace endocp::cli
