#include "engine/repeated_sets.h"

#include <sys/stat.h>

#include <algorithm>
#include <optional>
#include <stdexcept>

#include <fmt/format.h>

#include "engine/episode_set_reader.h"

namespace endocp {
namespace {

struct Seen {
  const SetInput* input = nullptr;
  bool has_id = false;
  dev_t device = 0;
  ino_t inode = 0;
  std::optional<RunProvenance> run;  // none: the file has no readable provenance
  int64_t begin = 0, end = 0;        // the run's episodes it holds
};

Seen Describe(const SetInput& in) {
  Seen s;
  s.input = &in;
  struct stat st {};
  if (stat(in.path.c_str(), &st) == 0) {
    s.has_id = true;
    s.device = st.st_dev;
    s.inode = st.st_ino;
  }
  try {
    s.run = ReadRunProvenance(in.path);
  } catch (const std::exception&) {
    s.run.reset();
  }
  s.begin = 0;
  s.end = in.episodes;
  if (s.run && s.run->is_shard()) {
    s.begin = s.run->shard_begin;
    s.end = s.run->shard_end;
  }
  return s;
}

std::string Where(const SetInput& in) {
  return in.group == "/" ? "'" + in.path + "'" : fmt::format("'{}' group '{}'", in.path, in.group);
}

std::string Problem(const Seen& a, const Seen& b) {
  if (a.input->group != b.input->group) return "";
  if (a.input->path == b.input->path)
    return fmt::format("{} is given twice", Where(*a.input));
  if (a.has_id && b.has_id && a.device == b.device && a.inode == b.inode)
    return fmt::format("{} and {} are one file under two names", Where(*a.input),
                       Where(*b.input));
  if (!a.run || !b.run) return "";
  if (a.run->seed != b.run->seed || a.run->config_text != b.run->config_text) return "";
  const int64_t lo = std::max(a.begin, b.begin), hi = std::min(a.end, b.end);
  if (lo >= hi) return "";
  return fmt::format("{} and {} hold the same episodes [{}, {}) of one run (seed {}, one "
                     "configuration)",
                     Where(*a.input), Where(*b.input), lo, hi, a.run->seed);
}

}  // namespace

std::string RepeatedEpisodesProblem(const std::vector<SetInput>& inputs) {
  if (inputs.size() < 2) return "";
  std::vector<Seen> seen;
  seen.reserve(inputs.size());
  for (const SetInput& in : inputs) {
    Seen s = Describe(in);
    for (const Seen& earlier : seen) {
      const std::string p = Problem(earlier, s);
      if (!p.empty()) return p + "; " + kRepeatedEpisodesAdvice;
    }
    seen.push_back(std::move(s));
  }
  return "";
}

}  // namespace endocp
