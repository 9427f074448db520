#include "engine/journal.h"

#include <fcntl.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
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

// The exception for a failed write of `path`: WriteFailure (exit 1, "--resume once there is
// room") when the system refused it for lack of room or a failing device, else a plain
// runtime_error.
[[noreturn]] void ThrowWriteError(const std::string& path, const std::string& what, int err) {
  const std::string plain = DescribeWriteErrno(err);
  if (!plain.empty()) throw WriteFailure(fmt::format("cannot write '{}' ({}): {}", path, what, plain));
  throw std::runtime_error(fmt::format("{}: cannot write '{}': {}", path, what, std::strerror(err)));
}

// Writes `text` to `path` atomically (common/atomic_file.h), through a temporary file that
// this call creates exclusively (a planted file or link under its name is never followed).
void WriteAtomically(const std::string& path, const std::string& text) {
  const std::string temp = TemporaryPathFor(path);
  const int fd = CreateExclusiveFile(temp);
  if (fd < 0) ThrowWriteError(path, temp, errno);
  size_t done = 0;
  int err = 0;
  while (done < text.size()) {
    const ssize_t n = write(fd, text.data() + done, text.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) {
      err = n < 0 ? errno : EIO;
      break;
    }
    done += static_cast<size_t>(n);
  }
  if (close(fd) != 0 && err == 0) err = errno;
  if (err != 0) {
    unlink(temp.c_str());
    ThrowWriteError(path, temp, err);
  }
  const std::string failure = CommitAtomically(temp, path);
  if (!failure.empty()) throw std::runtime_error(fmt::format("{}: {}", path, failure));
}

// A unit name is "[s<seed>.]<kind><rest>" with a kind of kUnitKinds and characters of
// [A-Za-z0-9_.-]; its file is "<name>.h5".
constexpr const char* kUnitKinds[] = {"episodes.", "set.", "predictor.", "checkpoint"};

bool IsUnitName(const std::string& name) {
  for (char c : name) {
    const bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') ||
                    c == '_' || c == '.' || c == '-';
    if (!ok) return false;
  }
  size_t at = 0;
  if (name.size() > 2 && name[0] == 's' && std::isdigit(static_cast<unsigned char>(name[1]))) {
    at = 1;
    while (at < name.size() && std::isdigit(static_cast<unsigned char>(name[at]))) ++at;
    if (at == name.size() || name[at] != '.') return false;
    ++at;
  }
  for (const char* kind : kUnitKinds)
    if (name.compare(at, std::strlen(kind), kind) == 0) return true;
  return false;
}

bool IsUnitFileName(const std::string& name) {
  constexpr char kExt[] = ".h5";
  const size_t n = name.size(), e = sizeof kExt - 1;
  return n > e && name.compare(n - e, e, kExt) == 0 && IsUnitName(name.substr(0, n - e));
}

// The journal's own entries: its three text files, its unit files (UnitPath's names) and
// the temporaries of both. Everything else in a journal directory is someone else's.

bool IsOwnEntry(const std::string& name) {
  if (name == kManifest || name == kOwner || name == kToken) return true;
  if (IsUnitFileName(name)) return true;
  const size_t at = name.rfind(kTemporaryMarker);
  if (at == std::string::npos || !IsTemporaryName(name)) return false;
  const std::string base = name.substr(0, at);
  return base == kManifest || base == kOwner || base == kToken || IsUnitFileName(base);
}

// The entries of `dir` that are not the journal's own, as "'name' (kind)": a file of the
// journal's names that is not a regular file (a link, a directory) is someone else's too.
std::vector<std::string> ForeignEntries(const std::string& dir) {
  std::vector<std::string> foreign;
  std::error_code ec;
  for (fs::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec)) {
    const std::string name = it->path().filename().string();
    const fs::file_status st = it->symlink_status(ec);
    if (ec) break;
    if (IsOwnEntry(name) && fs::is_regular_file(st)) continue;
    const char* kind = fs::is_directory(st) ? "a directory"
                       : fs::is_symlink(st) ? "a symbolic link"
                       : fs::is_regular_file(st) ? "a file"
                                                 : "a special file";
    foreign.push_back(fmt::format("'{}' ({})", name, kind));
  }
  if (ec) foreign.push_back(fmt::format("(cannot list the directory: {})", ec.message()));
  std::sort(foreign.begin(), foreign.end());
  return foreign;
}

std::string ListSome(const std::vector<std::string>& items) {
  constexpr size_t kShown = 4;
  std::string text;
  for (size_t i = 0; i < items.size() && i < kShown; ++i) text += (i ? ", " : "") + items[i];
  if (items.size() > kShown) text += fmt::format(" and {} more", items.size() - kShown);
  return text;
}

// Deletes the journal's own regular files in `dir` (never a link, a directory or another
// name), then the directory if that emptied it. Returns the entries left, "" when none.
std::string RemoveOwnEntries(const std::string& dir) {
  std::error_code ec;
  std::vector<fs::path> own;
  for (fs::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec)) {
    const std::string name = it->path().filename().string();
    const fs::file_status st = it->symlink_status(ec);
    if (!ec && IsOwnEntry(name) && fs::is_regular_file(st)) own.push_back(it->path());
  }
  for (const fs::path& p : own) {
    if (unlink(p.c_str()) != 0 && errno != ENOENT)
      throw std::runtime_error(fmt::format("{}: cannot remove: {}", p.string(), std::strerror(errno)));
  }
  if (rmdir(dir.c_str()) == 0 || errno == ENOENT) return "";
  const int err = errno;
  const std::vector<std::string> foreign = ForeignEntries(dir);
  if (foreign.empty())
    throw std::runtime_error(fmt::format("{}: cannot remove: {}", dir, std::strerror(err)));
  return ListSome(foreign);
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
  // O_NOFOLLOW: a journal reached through a symbolic link is not one endocp made.
  const int fd = open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_NOFOLLOW | O_CLOEXEC);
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
    // A line that one side lacks (the other reached its inputs or its end): say so rather
    // than quote the header that follows the configuration.
    const std::string header(kInputsHeader, sizeof kInputsHeader - 2);  // without '\n'
    const auto quoted = [&](const std::string& l) {
      return l == header || l == "(nothing)" ? std::string("no such line") : "'" + l + "'";
    };
    return fmt::format("the interrupted run has {}, this one {}", quoted(la), quoted(lb));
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
    const fs::file_status st = fs::symlink_status(j->dir_, ec);
    if (fs::exists(st)) {
      if (!fs::is_directory(st)) {
        throw std::invalid_argument(fmt::format(
            "'{}' exists and is {}, not a journal directory endocp made; move it away, then "
            "rerun", j->dir_, fs::is_symlink(st) ? "a symbolic link" : "not a directory"));
      }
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
    // locked under a fresh temporary name, then renamed, so no other run can ever see it
    // unlocked and a kill can never leave a journal without a manifest. mkdir never
    // follows a link and fails on any existing name.
    const std::string temp_dir = TemporaryPathFor(j->dir_);
    if (mkdir(temp_dir.c_str(), 0777) != 0) {
      const int err = errno;
      if (!DescribeWriteErrno(err).empty()) ThrowWriteError(j->dir_, temp_dir, err);
      throw std::runtime_error(UnwritableOutputMessage(output_path, temp_dir, err));
    }
    // Until the rename, a failure removes what this call made (and only that).
    struct Unmake {
      const std::string& dir;
      bool done = false;
      ~Unmake() {
        if (done) return;
        try {
          (void)RemoveOwnEntries(dir);
        } catch (...) {  // nothing more can be done about a directory we cannot remove
        }
      }
    } unmake{temp_dir};
    const int fd = TryLockDirectory(temp_dir);
    if (fd < 0) {
      throw std::runtime_error(fmt::format("{}: cannot lock the journal directory: {}", temp_dir,
                                           std::strerror(errno)));
    }
    j->lock_fd_ = fd;
    WriteAtomically(temp_dir + "/" + kManifest, ManifestText(identity));
    WriteAtomically(temp_dir + "/" + kOwner, OwnerText());
    const std::string failure = CommitAtomically(temp_dir, j->dir_);
    if (failure.empty()) {
      unmake.done = true;
      return j;
    }
    // CommitAtomically removed the temporary directory.
    unmake.done = true;
    close(j->lock_fd_);
    j->lock_fd_ = -1;
    if (!fs::exists(fs::symlink_status(j->dir_, ec)))
      throw std::runtime_error(fmt::format("{}: {}", j->dir_, failure));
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
  // Nothing in the directory may be someone else's: a resume deletes stale temporaries
  // and, at the end, the journal's files, so it must know each entry is its own.
  const std::vector<std::string> foreign = ForeignEntries(dir_);
  if (!foreign.empty()) {
    throw std::invalid_argument(fmt::format(
        "--resume refused: '{}' holds {}, which endocp did not write there; move {} out of "
        "the directory, then resume",
        dir_, ListSome(foreign), foreign.size() == 1 ? "it" : "them"));
  }
  resumed_ = true;
  // Under the lock, temporary files of writers that were killed are incomplete by
  // definition: the units in flight, and the killed run's own output "<out>.tmp-<pid>-…".
  // Only regular files of those names go (a link or a directory is never endocp's).
  for (const auto& e : fs::directory_iterator(dir_)) {
    if (IsTemporaryName(e.path().filename().string()) && e.is_regular_file(ec) &&
        !e.is_symlink(ec)) {
      fs::remove(e.path(), ec);
    }
  }
  const fs::path out = fs::absolute(output_path);
  const std::string out_name = out.filename().string();
  for (const auto& e : fs::directory_iterator(out.parent_path(), ec)) {
    if (IsTemporaryNameFor(e.path().filename().string(), out_name) &&
        fs::is_regular_file(e.symlink_status(ec))) {
      fs::remove(e.path(), ec);
    }
  }
  WriteAtomically(dir_ + "/" + kOwner, OwnerText());
}

RunJournal::~RunJournal() {
  if (lock_fd_ >= 0) close(lock_fd_);
}


std::string RunJournal::UnitPath(const std::string& unit) const {
  const std::string name = unit_prefix_ + unit;
  if (!IsUnitName(name))
    throw std::invalid_argument("journal unit name '" + name + "' is not one the journal knows");
  return dir_ + "/" + name + ".h5";
}

bool RunJournal::Has(const std::string& name) const {
  std::error_code ec;
  return fs::is_regular_file(fs::symlink_status(UnitPath(name), ec));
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

std::string RunJournal::Remove() {
  if (attached_) throw std::logic_error("RunJournal::Remove: the journal is another process's");
  const std::string left = RemoveOwnEntries(dir_);
  removed_ = true;
  if (left.empty()) return "";
  return fmt::format("'{}' was left in place: it holds {}, which endocp did not write there",
                     dir_, left);
}

}  // namespace endocp
