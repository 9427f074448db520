// Checking a whole file endocp wrote (`endocp verify`): every chunk of every dataset is read,
// so HDF5 checks each Fletcher-32 checksum, and then the readers of the file's kind run
// their own validation (offsets, shapes, enums, the NaN policy, provenance, model
// attributes) over all of it. Nothing is checked twice in two ways: the invariants are the
// readers' (EpisodeSetReader, ReadRunProvenance, LoadLstmModel).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace endocp {

struct FileCheck {
  std::string kind = "unknown";       // "simulate file", "run file", …; "unknown" if none fits
  int64_t datasets = 0;               // datasets found
  int64_t datasets_with_data = 0;     // of which have stored values (storage allocated)
  int64_t checksummed = 0;            // of those, stored with the Fletcher-32 filter
  // One line per problem, each "<file>: <object>: <what is wrong>"; empty = the file is OK.
  std::vector<std::string> problems;
};

// The kinds VerifyFile recognises, in the order it tries them (for --help).
std::vector<std::string> CheckedFileKinds();

// Never throws for a bad file: every problem (unreadable, damaged, of no known kind) is a
// line of `problems`. Reads the whole file once; memory is bounded by a 64 MiB block.
FileCheck VerifyFile(const std::string& path);

}  // namespace endocp
