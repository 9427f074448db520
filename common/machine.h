// What this process may use of the machine: its cores, and the thread counts that bound.
#pragma once

#include "common/bounds.h"

namespace endocp {

// Cores this process may run on (its CPU affinity mask, which Slurm, taskset and cgroups
// set), at least 1.
int UsableCores();

// Worker threads a setting may ask for: kThreadsPerCore × UsableCores(). More threads than
// cores only add memory (every worker holds its solvers, predictor and buffers) and
// contention; a value far above the cores (--threads 100000) is a typo that would exhaust
// the machine, so settings refuse it.
inline constexpr int kThreadsPerCore = 4;
int MaxWorkerThreads();

// Throws InvalidSetting(&threads, name, …) unless 0 <= threads <= MaxWorkerThreads() (0 is
// "all cores"): "expected 0 (all cores) up to 4 x the 2 usable cores = 8, got 100000".
void RequireThreadCount(const int& threads, const char* name);

// For --help: "0 = all cores; at most 4 x the usable cores".
inline constexpr char kThreadsLimitHelp[] = "0 = all cores; at most 4 x the usable cores";

}  // namespace endocp
