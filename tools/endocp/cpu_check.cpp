// Refuses to start on a CPU that lacks an instruction set this build was compiled for
// (CMake option ENDOCP_ISA), with a message, instead of dying of SIGILL somewhere later.
//
// This file is compiled for the generic x86-64 baseline whatever ENDOCP_ISA is
// (tools/CMakeLists.txt), and the check runs as a high-priority constructor of the endocp
// executable, before any static initialiser or main() compiled for the wider level.
// ENDOCP_ISA_LEVEL: 1 = x86-64, 2 = x86-64-v2, 3 = x86-64-v3, 4 = x86-64-v4, 0 = no check
// (native or none: the compiler's choice for the build machine).
#include <unistd.h>

#include <cstring>

#ifndef ENDOCP_ISA_LEVEL
#define ENDOCP_ISA_LEVEL 0
#endif
#ifndef ENDOCP_ISA_NAME
#define ENDOCP_ISA_NAME "none"
#endif

namespace {

void Append(char* buffer, size_t size, const char* text) {
  const size_t used = std::strlen(buffer);
  if (used + 1 < size) std::strncat(buffer, text, size - used - 1);
}

#if defined(__x86_64__) && ENDOCP_ISA_LEVEL >= 2
// The x86-64 micro-architecture levels (psABI), the features a level adds that GCC's
// __builtin_cpu_supports can name.
void CheckCpu(char* missing, size_t size) {
  __builtin_cpu_init();
  const auto need = [&](bool has, const char* name) {
    if (has) return;
    Append(missing, size, " ");
    Append(missing, size, name);
  };
  need(__builtin_cpu_supports("popcnt"), "popcnt");
  need(__builtin_cpu_supports("sse3"), "sse3");
  need(__builtin_cpu_supports("ssse3"), "ssse3");
  need(__builtin_cpu_supports("sse4.1"), "sse4.1");
  need(__builtin_cpu_supports("sse4.2"), "sse4.2");
#if ENDOCP_ISA_LEVEL >= 3
  need(__builtin_cpu_supports("avx"), "avx");
  need(__builtin_cpu_supports("avx2"), "avx2");
  need(__builtin_cpu_supports("fma"), "fma");
  need(__builtin_cpu_supports("bmi"), "bmi");
  need(__builtin_cpu_supports("bmi2"), "bmi2");
#endif
#if ENDOCP_ISA_LEVEL >= 4
  need(__builtin_cpu_supports("avx512f"), "avx512f");
  need(__builtin_cpu_supports("avx512bw"), "avx512bw");
  need(__builtin_cpu_supports("avx512cd"), "avx512cd");
  need(__builtin_cpu_supports("avx512dq"), "avx512dq");
  need(__builtin_cpu_supports("avx512vl"), "avx512vl");
#endif
}

__attribute__((constructor(101))) void RefuseUnsupportedCpu() {
  char missing[256] = "";
  CheckCpu(missing, sizeof(missing));
  if (missing[0] == '\0') return;
  char message[768] = "endocp: this build was compiled for " ENDOCP_ISA_NAME
                      " (CMake option ENDOCP_ISA), and this CPU lacks:";
  Append(message, sizeof(message), missing);
  Append(message, sizeof(message),
         ".\nRebuild with -DENDOCP_ISA=x86-64 for any 64-bit x86 CPU (README, 'Building').\n");
  const ssize_t ignored = write(STDERR_FILENO, message, std::strlen(message));
  (void)ignored;
  _exit(1);
}
#endif

}  // namespace
