// Sizes of the slowest tests: the full size in Release, a smaller one in the sanitizer
// builds, which run the same checks through the same code paths several times slower
// (tests/CMakeLists.txt defines ENDOCP_TEST_SANITIZED there). Every property a test checks
// holds at both sizes; Release keeps the full ones, so coverage of the behaviour is the same.
#pragma once

namespace endocp::test {

#ifdef ENDOCP_TEST_SANITIZED
inline constexpr bool kSanitized = true;
#else
inline constexpr bool kSanitized = false;
#endif

// `full` in Release, `sanitized` under ASan + UBSan or TSan.
template <class T>
constexpr T Sized(T full, T sanitized) {
  return kSanitized ? sanitized : full;
}

}  // namespace endocp::test
