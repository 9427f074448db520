#include "tools/endocp/progress.h"

#include <unistd.h>

#include <fmt/format.h>

#include "tools/endocp/console.h"

namespace endocp::cli {

Progress::Progress(std::string label, int64_t total, bool enabled)
    : label_(std::move(label)),
      total_(total),
      enabled_(enabled),
      tty_(isatty(fileno(stderr)) != 0) {}

void Progress::Update(int64_t done, const std::string& extra) {
  if (!enabled_) return;
  const bool last = done >= total_;
  if (!last && since_print_.Seconds() < (tty_ ? 0.2 : 10.0)) return;
  since_print_.Restart();
  const double elapsed = since_start_.Seconds();
  const double rate = elapsed > 0 ? done / elapsed : 0.0;
  const double eta = rate > 0 ? (total_ - done) / rate : 0.0;
  const std::string line =
      fmt::format("{} {}/{} ({:.1f}%)  {:.1f}/s  elapsed {:.0f}s  eta {:.0f}s{}{}", label_, done,
                  total_, 100.0 * done / std::max<int64_t>(total_, 1), rate, elapsed, eta,
                  extra.empty() ? "" : "  ", extra);
  if (tty_) {
    PrintErr("\r\033[K{}", line);
  } else {
    PrintErr("[progress] {}\n", line);
  }
  std::fflush(stderr);
  printed_ = true;
}

void Progress::Finish() {
  if (enabled_ && tty_ && printed_) PrintErr("\n");
}

}  // namespace endocp::cli
