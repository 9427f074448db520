#include "common/machine.h"

#include <sched.h>

#include <algorithm>
#include <string>
#include <thread>

namespace endocp {

int UsableCores() {
  cpu_set_t set;
  CPU_ZERO(&set);
  if (sched_getaffinity(0, sizeof set, &set) == 0) return std::max(1, CPU_COUNT(&set));
  return std::max(1u, std::thread::hardware_concurrency());
}

int MaxWorkerThreads() { return kThreadsPerCore * UsableCores(); }

void RequireThreadCount(const int& threads, const char* name) {
  const int cores = UsableCores();
  RequireField(threads >= 0 && threads <= kThreadsPerCore * cores, threads, name,
               "expected 0 (all cores) up to " + std::to_string(kThreadsPerCore) + " x the " +
                   std::to_string(cores) + " usable cores = " +
                   std::to_string(kThreadsPerCore * cores) + ", got " + std::to_string(threads));
}

}  // namespace endocp
