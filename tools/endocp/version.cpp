// What identifies this build: for --version, for the journal a resume must match, and for
// the provenance of every output file (tools/endocp/build_info.h has the strings).
#include <fmt/format.h>

#include "tools/endocp/build_info.h"
#include "tools/endocp/commands.h"

namespace endocp::cli {

std::string CodeVersion() {
  // The ISA level and the compiler change the rounding of fused operations, so a resume
  // across them would not give an uninterrupted run's bytes.
  return fmt::format("endocp {} ({}, {}, {})", build_info::Version(), build_info::GitCommit(),
                     build_info::Isa(), build_info::Compiler());
}

std::string VersionText() {
  return fmt::format("endocp {}\ncommit {}\ncompiler {}, {} build, ISA {}\nflags {}\nlibraries {}",
                     build_info::Version(), build_info::GitCommit(), build_info::Compiler(),
                     build_info::BuildType(), build_info::Isa(), build_info::CompileFlags(),
                     LibraryVersions());
}

std::string BuildSummary() {
  return fmt::format("endocp {}, commit {}, {}, {} build, ISA {}, flags {}", build_info::Version(),
                     build_info::GitCommit(), build_info::Compiler(), build_info::BuildType(),
                     build_info::Isa(), build_info::CompileFlags());
}

void FillBuildProvenance(RunProvenance& p) {
  p.version = build_info::Version();
  p.git_commit = build_info::GitCommit();
  p.library_versions = LibraryVersions();
  p.compiler = build_info::Compiler();
  p.compile_flags = build_info::CompileFlags();
  p.isa = build_info::Isa();
}

}  // namespace endocp::cli
