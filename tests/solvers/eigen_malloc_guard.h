// Eigen's malloc guard, made to work in a Release build, for the translation units of the
// no-allocation test: test_native_solver.cpp includes this header first, and
// endocp_native_nomalloc (tests/CMakeLists.txt) force-includes it into its copy of the
// native core, so both are compiled alike (and native_core.h's inline namespace picks the
// guarded copy in both).
//
// Eigen checks set_is_malloc_allowed(false) only in code compiled with
// EIGEN_RUNTIME_NO_MALLOC, and only through eigen_assert, which NDEBUG removes; so
// eigen_assert is redefined: the guard's assertion is counted, any other aborts. Which
// one an assertion is follows from its text at compile time, so the aborting ones are
// [[noreturn]] for the compiler (no -Warray-bounds on paths past a failed index check).
#pragma once

#ifdef EIGEN_CORE_H
#error "eigen_malloc_guard.h must come before any Eigen header"
#endif

#include <atomic>

#define EIGEN_RUNTIME_NO_MALLOC

namespace endocp_test {

extern std::atomic<long> g_eigen_assert_failures;     // failures of the malloc guard
extern std::atomic<const char*> g_last_eigen_assert;  // the last one's text

// True when `text` contains the malloc guard's message.
constexpr bool IsMallocGuard(const char* text) {
  constexpr char kMessage[] = "heap allocation is forbidden";
  for (; *text != '\0'; ++text) {
    int i = 0;
    while (kMessage[i] != '\0' && text[i] == kMessage[i]) ++i;
    if (kMessage[i] == '\0') return true;
  }
  return false;
}

void CountMallocGuardFailure(const char* what);
[[noreturn]] void AbortOnEigenAssert(const char* what);  // any other assertion is a real bug

// Makes one Eigen heap allocation in a translation unit of endocp_native_nomalloc, so a
// test can see that the guard works there.
void AllocateInGuardedLibrary();

}  // namespace endocp_test

#define eigen_assert(x)                                                  \
  do {                                                                   \
    if constexpr (::endocp_test::IsMallocGuard(#x)) {                    \
      if (!(x)) ::endocp_test::CountMallocGuardFailure(#x);              \
    } else if (!(x)) {                                                   \
      ::endocp_test::AbortOnEigenAssert(#x);                             \
    }                                                                    \
  } while (false)
