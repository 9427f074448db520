// Wall-clock intervals on the steady clock, for timings reported to people (never for
// results: nothing computed may depend on a Stopwatch).
#pragma once

#include <chrono>

namespace endocp {

class Stopwatch {
 public:
  using Clock = std::chrono::steady_clock;

  Stopwatch() : start_(Clock::now()) {}
  void Restart() { start_ = Clock::now(); }
  double Seconds() const { return SecondsSince(start_); }  // since construction or Restart
  Clock::time_point start() const { return start_; }

  static double SecondsSince(Clock::time_point t0) {
    return std::chrono::duration<double>(Clock::now() - t0).count();
  }

 private:
  Clock::time_point start_;
};

}  // namespace endocp
