// What this endocp binary was built from and how: the strings of `--version` and of every
// output file's provenance (docs/file_format.md, "Root attributes"). The definitions are
// generated at build time (cmake/write_build_info.cmake), so the commit is the one that was
// built, with "-dirty" when tracked files differed from it; a new commit recompiles only
// the generated file.
#pragma once

namespace endocp::build_info {

const char* Version();       // project version, e.g. "0.1.0"
const char* GitCommit();     // 12 hex digits of HEAD, "-dirty" appended; "unknown" outside git
const char* Compiler();      // e.g. "GNU 12.2.0"
const char* CompileFlags();  // the flags every endocp source was compiled with
const char* Isa();           // the CMake option ENDOCP_ISA: x86-64-v3, x86-64, native, none, …
const char* BuildType();     // CMAKE_BUILD_TYPE, e.g. "Release"

}  // namespace endocp::build_info
