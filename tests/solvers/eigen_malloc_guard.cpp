// The counters and the probe of eigen_malloc_guard.h, compiled into endocp_native_nomalloc
// (which force-includes that header).

#include "tests/solvers/eigen_malloc_guard.h"

#include <cstdio>
#include <cstdlib>

#include <Eigen/Core>

namespace endocp_test {

std::atomic<long> g_eigen_assert_failures{0};
std::atomic<const char*> g_last_eigen_assert{""};

void CountMallocGuardFailure(const char* what) {
  ++g_eigen_assert_failures;
  g_last_eigen_assert = what;
}

void AbortOnEigenAssert(const char* what) {
  std::fprintf(stderr, "eigen_assert failed: %s\n", what);
  std::abort();
}

void AllocateInGuardedLibrary() {
  Eigen::VectorXd probe(64);
  probe.setOnes();
  volatile double sum = probe.sum();  // volatile: the allocation cannot be elided
  static_cast<void>(sum);
}

}  // namespace endocp_test
