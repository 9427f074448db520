#include "engine/journal.h"

#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <vector>

#include <fmt/format.h>

#include "common/atomic_file.h"

namespace endocp {
namespace {

namespace fs = std::filesystem;

constexpr char kManifest[] = "manifest.txt";
constexpr char kMagic[] = "endocp-journal 1";

std::string ManifestText(const RunJournal::Identity& id) {
  return fmt::format("{}\nversion = {}\n--- configuration ---\n{}", kMagic, id.version,
                     id.config_text);
}

// Writes `text` to `path` atomically (common/atomic_file.h).
void WriteAtomically(const std::string& path, const std::string& text) {
  const std::string temp = TemporaryPathFor(path);
  {
    std::ofstream out(temp, std::ios::binary | std::ios::trunc);
    out << text;
    out.flush();
    if (!out) {
      std::remove(temp.c_str());
      throw std::runtime_error(fmt::format("{}: cannot write '{}'", path, temp));
    }
  }
  const std::string failure = CommitAtomically(temp, path);
  if (!failure.empty()) throw std::runtime_error(fmt::format("{}: {}", path, failure));
}

// The first line that differs, for the refusal message.
std::string FirstDifference(const std::string& a, const std::string& b) {
  std::istringstream sa(a), sb(b);
  std::string la, lb;
  while (true) {
    const bool ga = static_cast<bool>(std::getline(sa, la));
    const bool gb = static_cast<bool>(std::getline(sb, lb));
    if (!ga && !gb) return "";
    if (!ga) la = "(nothing)";
    if (!gb) lb = "(nothing)";
    if (la != lb) return fmt::format("the interrupted run has '{}', this one '{}'", la, lb);
  }
}

}  // namespace

std::unique_ptr<RunJournal> RunJournal::Open(const std::string& output_path,
                                             const Identity& identity, bool resume) {
  std::unique_ptr<RunJournal> j(new RunJournal());
  j->dir_ = output_path + ".parts";
  const std::string manifest = j->dir_ + "/" + kManifest;
  std::error_code ec;
  const bool exists = fs::exists(j->dir_, ec);
  if (exists && !resume) {
    throw std::invalid_argument(fmt::format(
        "'{}' holds the completed work of an interrupted run with this output; rerun with "
        "--resume to continue it, or delete that directory to start again",
        j->dir_));
  }
  if (exists) {
    std::ifstream in(manifest, std::ios::binary);
    if (!in) {
      throw std::invalid_argument(fmt::format(
          "--resume: '{}' has no manifest ({}), so it is not a journal endocp can continue; "
          "delete it to start again",
          j->dir_, kManifest));
    }
    std::stringstream text;
    text << in.rdbuf();
    const std::string want = ManifestText(identity);
    if (text.str() != want) {
      const std::string old = text.str();
      const bool same_version = old.rfind(fmt::format("{}\nversion = {}\n", kMagic, identity.version), 0) == 0;
      throw std::invalid_argument(fmt::format(
          "--resume refused: the {} differs from the interrupted run's ({}); resume with the "
          "same options and the same endocp, or delete '{}' to start again",
          same_version ? "configuration" : "endocp version", FirstDifference(old, want), j->dir_));
    }
    j->resumed_ = true;
    // Temporary files of writers that were killed are incomplete by definition: the units
    // in flight, and the killed run's own output "<out>.tmp-<pid>".
    for (const auto& e : fs::directory_iterator(j->dir_)) {
      if (IsTemporaryName(e.path().filename().string())) fs::remove(e.path(), ec);
    }
    const fs::path out = fs::absolute(output_path);
    const std::string stale = out.filename().string() + kTemporaryMarker;
    for (const auto& e : fs::directory_iterator(out.parent_path(), ec)) {
      if (e.path().filename().string().rfind(stale, 0) == 0) fs::remove(e.path(), ec);
    }
    return j;
  }
  // The directory appears only with its manifest in it: built under a temporary name,
  // then renamed, so a kill can never leave a journal without one.
  const std::string temp_dir = TemporaryPathFor(j->dir_);
  fs::remove_all(temp_dir, ec);
  if (!fs::create_directory(temp_dir, ec) || ec) {
    throw std::runtime_error(fmt::format("{}: cannot create the journal directory: {}", temp_dir,
                                         ec ? ec.message() : "it appeared meanwhile"));
  }
  WriteAtomically(temp_dir + "/" + kManifest, ManifestText(identity));
  const std::string failure = CommitAtomically(temp_dir, j->dir_);
  if (!failure.empty()) throw std::runtime_error(fmt::format("{}: {}", j->dir_, failure));
  return j;
}

RunJournal::~RunJournal() = default;

std::string RunJournal::UnitPath(const std::string& name) const {
  for (char c : name) {
    const bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') ||
                    c == '_' || c == '.' || c == '-';
    if (!ok) throw std::invalid_argument("journal unit name '" + name + "' has a bad character");
  }
  return dir_ + "/" + name + ".h5";
}

bool RunJournal::Has(const std::string& name) const {
  std::error_code ec;
  return fs::is_regular_file(UnitPath(name), ec);
}

void RunJournal::Remove() {
  std::error_code ec;
  fs::remove_all(dir_, ec);
  if (ec) throw std::runtime_error(fmt::format("{}: cannot remove: {}", dir_, ec.message()));
  removed_ = true;
}

}  // namespace endocp
