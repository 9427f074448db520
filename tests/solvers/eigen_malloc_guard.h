// Eigen's malloc guard, made to work in a Release build, for the translation units of the
// no-allocation test: test_native_solver.cpp includes this header first, and
// endocp_native_nomalloc (tests/CMakeLists.txt) force-includes it into its copy of the
// native core, so both are compiled alike (and native_core.h's inline namespace picks the
// guarded copy in both).
//
// Eigen checks set_is_malloc_allowed(false) only in code compiled with
// EIGEN_RUNTIME_NO_MALLOC, and only through eigen_assert, which NDEBUG removes; so
// eigen_assert is redefined to count the guard's failures (and to abort on any other).
#pragma once

#ifdef EIGEN_CORE_H
#error "eigen_malloc_guard.h must come before any Eigen header"
#endif

#include <atomic>

#define EIGEN_RUNTIME_NO_MALLOC

namespace endocp_test {
extern std::atomic<long> g_eigen_assert_failures;       // failures of the malloc guard
extern std::atomic<const char*> g_last_eigen_assert;    // the last one's text
// Counts the malloc guard's assertion; any other Eigen assertion is a real bug: aborts.
void EigenAssertFailed(const char* what);
// Makes one Eigen heap allocation in a translation unit of endocp_native_nomalloc, so a
// test can see that the guard works there.
void AllocateInGuardedLibrary();
}  // namespace endocp_test

#define eigen_assert(x)                                           \
  do {                                                            \
    if (!(x)) ::endocp_test::EigenAssertFailed(#x);               \
  } while (false)
