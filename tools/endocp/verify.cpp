// endocp verify: reads every chunk of every dataset of each file (HDF5 checks the
// Fletcher-32 checksums) and runs the readers' own checks; prints OK or each problem.
#include <cstdio>
#include <memory>
#include <string>
#include <vector>

#include <fmt/format.h>
#include <fmt/ranges.h>

#include "engine/file_check.h"
#include "tools/endocp/commands.h"
#include "tools/endocp/validators.h"

namespace endocp::cli {
namespace {

struct VerifyOptions {
  std::vector<std::string> files;
  bool quiet = false;  // print only the problems (on stderr)
};

std::string ChecksumWord(const FileCheck& c) {
  if (c.checksummed == 0) return "no";
  if (c.checksummed == c.datasets_with_data) return "yes";
  return fmt::format("partly, {} of {} datasets with data", c.checksummed, c.datasets_with_data);
}

}  // namespace

std::function<int()> RegisterVerify(CLI::App& app) {
  auto opts = std::make_shared<VerifyOptions>();
  CLI::App* sub = app.add_subcommand(
      "verify",
      fmt::format(
          "Check files endocp wrote, whole: read every chunk of every dataset (HDF5 checks\n"
          "each chunk's Fletcher-32 checksum, which every command writes unless given\n"
          "--no-checksum), then run every check the readers make (episode offsets, shapes,\n"
          "enum labels, the NaN policy, the run provenance, model attributes).\n"
          "Kinds recognised: {}.\n"
          "Prints 'FILE: OK (kind, n datasets, checksummed yes/no)' for a clean file, else one\n"
          "line per problem naming the file and the dataset. Exit status: 0 if every file is\n"
          "clean, 1 if any is damaged or unreadable, 2 for a usage error (a file that does not\n"
          "exist is one: nothing is read then).\n"
          "Example: endocp verify run.h5 lstm.h5 run.h5.parts/*.h5",
          fmt::join(CheckedFileKinds(), ", ")));
  sub->add_option("files", opts->files, "Files to check (any number); a missing one is a usage "
                  "error (exit 2), before any file is read")
      ->required()
      ->check(InputFile());
  sub->add_flag("--quiet", opts->quiet,
                "Print nothing for a clean file, and each problem on stderr: the exit status "
                "tells");

  return [opts]() -> int {
    bool all_ok = true;
    for (const std::string& path : opts->files) {
      const FileCheck c = VerifyFile(path);
      if (c.problems.empty()) {
        if (opts->quiet) continue;
        fmt::print("{}: OK ({}, {} datasets, checksummed {})\n", path, c.kind, c.datasets,
                   ChecksumWord(c));
        continue;
      }
      all_ok = false;
      std::FILE* to = opts->quiet ? stderr : stdout;
      for (const std::string& line : c.problems) fmt::print(to, "{}\n", line);
      fmt::print(to, "{}: DAMAGED ({}, {} problem{})\n", path, c.kind, c.problems.size(),
                 c.problems.size() == 1 ? "" : "s");
    }
    std::fflush(stdout);
    return all_ok ? 0 : 1;
  };
}

}  // namespace endocp::cli
