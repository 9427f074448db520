#include "engine/journal.h"

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <vector>

#include <fmt/format.h>

#include "common/atomic_file.h"
#include "common/random.h"

namespace endocp {
namespace {

namespace fs = std::filesystem;

constexpr char kManifest[] = "manifest.txt";
constexpr char kOwner[] = "owner.txt";
constexpr char kToken[] = "ranks.txt";
constexpr char kMagic[] = "endocp-journal 1";

constexpr char kInputsHeader[] = "--- input files ---\n";

// One line per input file: "<option> <digest> <path>".
std::string InputsText(const RunJournal::Identity& id) {
  std::string text = kInputsHeader;
  for (const RunJournal::InputFile& f : id.inputs)
    text += fmt::format("{} {:016x} {}\n", f.option, RunJournal::FileDigest(f.path), f.path);
  return text;
}

std::string ManifestText(const RunJournal::Identity& id) {
  // The inputs after the configuration: a changed path shows as its option's line first.
  return fmt::format("{}\nversion = {}\n--- configuration ---\n{}{}", kMagic, id.version,
                     id.config_text, InputsText(id));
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

std::string HostName() {
  char host[256] = {};
  if (gethostname(host, sizeof host - 1) != 0) return "unknown host";
  return host;
}

std::string OwnerText() { return fmt::format("pid {}\nhost {}\n", getpid(), HostName()); }

// "pid P on host H" from an owner file, or what is known when it cannot be read.
std::string DescribeOwner(const std::string& dir) {
  std::ifstream in(dir + "/" + kOwner);
  std::string key, pid, host;
  while (in >> key) {
    if (key == "pid") in >> pid;
    if (key == "host") std::getline(in >> std::ws, host);
  }
  if (pid.empty()) return "another process";
  return fmt::format("process {} on host {}", pid, host.empty() ? "?" : host);
}

// Opens `dir` and takes its flock without waiting; -1 (errno set) when that fails.
int TryLockDirectory(const std::string& dir) {
  const int fd = open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd < 0) return -1;
  if (flock(fd, LOCK_EX | LOCK_NB) != 0) {
    const int err = errno;
    close(fd);
    errno = err;
    return -1;
  }
  return fd;
}

// The first line that differs between two manifests, for the refusal message: a
// configuration line names its key; an input line says which file has other content.
std::string FirstDifference(const std::string& a, const std::string& b) {
  std::istringstream sa(a), sb(b);
  std::string la, lb;
  while (true) {
    const bool ga = static_cast<bool>(std::getline(sa, la));
    const bool gb = static_cast<bool>(std::getline(sb, lb));
    if (!ga && !gb) return "";
    if (!ga) la = "(nothing)";
    if (!gb) lb = "(nothing)";
    if (la == lb) continue;
    // An input line "<option> <16 hex digits> <path>" of the same option: other bytes.
    const size_t sp = lb.find(' ');
    constexpr size_t kDigits = 16;
    if (lb.rfind("--", 0) == 0 && sp != std::string::npos && lb.size() > sp + kDigits + 2 &&
        la.size() > sp + kDigits && la.rfind(lb.substr(0, sp + 1), 0) == 0) {
      return fmt::format("the input file of {} ('{}') has other content: digest {}, the "
                         "interrupted run's {}",
                         lb.substr(0, sp), lb.substr(sp + kDigits + 2), lb.substr(sp + 1, kDigits),
                         la.substr(sp + 1, kDigits));
    }
    return fmt::format("the interrupted run has '{}', this one '{}'", la, lb);
  }
}

}  // namespace

uint64_t RunJournal::FileDigest(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::error_code ec;
  const uintmax_t size = fs::file_size(path, ec);
  if (!in || ec) throw std::runtime_error(fmt::format("{}: cannot read the file", path));
  uint64_t h = HashChain(size);
  std::vector<char> block(1 << 16);  // a multiple of 8 bytes
  while (in) {
    in.read(block.data(), static_cast<std::streamsize>(block.size()));
    const size_t got = static_cast<size_t>(in.gcount());
    for (size_t i = 0; i < got; i += 8) {
      uint64_t word = 0;
      for (size_t b = 0; b < 8 && i + b < got; ++b)
        word |= static_cast<uint64_t>(static_cast<unsigned char>(block[i + b])) << (8 * b);
      h = HashChain(h, word);
    }
  }
  if (in.bad()) throw std::runtime_error(fmt::format("{}: cannot read the file", path));
  return h;
}

std::unique_ptr<RunJournal> RunJournal::Open(const std::string& output_path,
                                             const Identity& identity, bool resume) {
  std::unique_ptr<RunJournal> j(new RunJournal());
  j->dir_ = DirectoryFor(output_path);
  std::error_code ec;
  // Two passes at most: a journal another run creates between our look and our rename is
  // handled as an existing one.
  for (int pass = 0; pass < 2; ++pass) {
    if (fs::exists(j->dir_, ec)) {
      j->LockExisting();
      if (!resume) {
        throw std::invalid_argument(fmt::format(
            "'{}' holds the completed work of an interrupted run with this output; rerun with "
            "--resume to continue it, or delete that directory to start again",
            j->dir_));
      }
      j->Reopen(identity, output_path);
      return j;
    }
    // The directory appears only with its manifest, its owner and its lock: built and
    // locked under a temporary name, then renamed, so no other run can ever see it unlocked
    // and a kill can never leave a journal without a manifest.
    const std::string temp_dir = TemporaryPathFor(j->dir_);
    fs::remove_all(temp_dir, ec);
    if (!fs::create_directory(temp_dir, ec) && !ec) {
      throw std::runtime_error(fmt::format("{}: cannot create the journal directory: it "
                                           "appeared meanwhile", temp_dir));
    }
    if (ec) {
      // Refused by the directory itself, whoever runs (root too: /proc, /sys, a read-only
      // mount), so this names the output rather than the journal it was making.
      const fs::path parent = fs::absolute(output_path).parent_path();
      std::error_code exists_ec;
      const bool missing = !fs::is_directory(parent, exists_ec);
      throw std::runtime_error(fmt::format(
          "'{}' cannot be written: directory '{}' {} (creating '{}': {})", output_path,
          parent.string(), missing ? "does not exist" : "is not writable", temp_dir,
          ec.message()));
    }
    const int fd = TryLockDirectory(temp_dir);
    if (fd < 0) {
      const std::string why = std::strerror(errno);
      fs::remove_all(temp_dir, ec);
      throw std::runtime_error(fmt::format("{}: cannot lock the journal directory: {}", temp_dir, why));
    }
    j->lock_fd_ = fd;
    WriteAtomically(temp_dir + "/" + kManifest, ManifestText(identity));
    WriteAtomically(temp_dir + "/" + kOwner, OwnerText());
    const std::string failure = CommitAtomically(temp_dir, j->dir_);
    if (failure.empty()) return j;
    close(j->lock_fd_);
    j->lock_fd_ = -1;
    if (!fs::exists(j->dir_, ec)) throw std::runtime_error(fmt::format("{}: {}", j->dir_, failure));
  }
  throw std::runtime_error(fmt::format("{}: the journal directory keeps changing", j->dir_));
}

void RunJournal::LockExisting() {
  lock_fd_ = TryLockDirectory(dir_);
  if (lock_fd_ >= 0) return;
  if (errno == EWOULDBLOCK) {
    throw std::invalid_argument(fmt::format(
        "'{}' is being written by another endocp run ({}, which holds the lock on '{}'); "
        "wait for it to finish or stop it, then rerun (with --resume to continue its work)",
        dir_.substr(0, dir_.size() - 6), DescribeOwner(dir_), dir_));
  }
  throw std::runtime_error(fmt::format("{}: cannot lock the journal directory: {}", dir_,
                                       std::strerror(errno)));
}

void RunJournal::Reopen(const Identity& identity, const std::string& output_path) {
  std::error_code ec;
  std::ifstream in(dir_ + "/" + kManifest, std::ios::binary);
  if (!in) {
    throw std::invalid_argument(fmt::format(
        "--resume: '{}' has no manifest ({}), so it is not a journal endocp can continue; "
        "delete it to start again",
        dir_, kManifest));
  }
  std::stringstream text;
  text << in.rdbuf();
  const std::string want = ManifestText(identity);
  if (text.str() != want) {
    const std::string old = text.str();
    const bool same_version =
        old.rfind(fmt::format("{}\nversion = {}\n", kMagic, identity.version), 0) == 0;
    const std::string difference = FirstDifference(old, want);
    const char* what = !same_version                                   ? "endocp version"
                       : difference.rfind("the input file", 0) == 0 ? "input"
                                                                      : "configuration";
    throw std::invalid_argument(fmt::format(
        "--resume refused: the {} differs from the interrupted run's ({}); resume with the "
        "same options, input files and endocp, or delete '{}' to start again",
        what, difference, dir_));
  }
  resumed_ = true;
  // Under the lock, temporary files of writers that were killed are incomplete by
  // definition: the units in flight, and the killed run's own output "<out>.tmp-<pid>".
  for (const auto& e : fs::directory_iterator(dir_)) {
    if (IsTemporaryName(e.path().filename().string())) fs::remove(e.path(), ec);
  }
  const fs::path out = fs::absolute(output_path);
  const std::string stale = out.filename().string() + kTemporaryMarker;
  for (const auto& e : fs::directory_iterator(out.parent_path(), ec)) {
    if (e.path().filename().string().rfind(stale, 0) == 0) fs::remove(e.path(), ec);
  }
  WriteAtomically(dir_ + "/" + kOwner, OwnerText());
}

RunJournal::~RunJournal() {
  if (lock_fd_ >= 0) close(lock_fd_);
}


std::string RunJournal::UnitPath(const std::string& unit) const {
  const std::string name = unit_prefix_ + unit;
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

void RunJournal::WriteToken(const std::string& token) const {
  WriteAtomically(dir_ + "/" + kToken, token + "\n");
}

bool RunJournal::ShowsToken(const std::string& token) const {
  std::ifstream in(dir_ + "/" + kToken, std::ios::binary);
  if (!in) return false;
  std::stringstream text;
  text << in.rdbuf();
  return text.str() == token + "\n";
}

std::string RunJournal::DirectoryFor(const std::string& output_path) {
  return output_path + ".parts";
}

std::unique_ptr<RunJournal> RunJournal::Attach(const std::string& output_path) {
  std::unique_ptr<RunJournal> j(new RunJournal());
  j->dir_ = DirectoryFor(output_path);
  j->attached_ = true;
  return j;
}

void RunJournal::Remove() {
  if (attached_) throw std::logic_error("RunJournal::Remove: the journal is another process's");
  std::error_code ec;
  fs::remove_all(dir_, ec);
  if (ec) throw std::runtime_error(fmt::format("{}: cannot remove: {}", dir_, ec.message()));
  removed_ = true;
}

}  // namespace endocp
