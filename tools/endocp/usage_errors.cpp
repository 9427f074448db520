#include "tools/endocp/usage_errors.h"

#include <algorithm>
#include <cstdlib>

#include <fmt/format.h>

#include "tools/endocp/console.h"

namespace endocp::cli {
namespace {

size_t EditDistance(const std::string& a, const std::string& b) {
  std::vector<size_t> row(b.size() + 1);
  for (size_t j = 0; j <= b.size(); ++j) row[j] = j;
  for (size_t i = 1; i <= a.size(); ++i) {
    size_t diagonal = row[0];
    row[0] = i;
    for (size_t j = 1; j <= b.size(); ++j) {
      const size_t above = row[j];
      row[j] = std::min({row[j] + 1, row[j - 1] + 1, diagonal + (a[i - 1] == b[j - 1] ? 0 : 1)});
      diagonal = above;
    }
  }
  return row[b.size()];
}

// A command-line word that is a value, not an option: "-", or a number such as -0.5.
bool IsValueWord(const std::string& word) {
  if (word.size() < 2 || word[0] != '-') return true;
  char* end = nullptr;
  std::strtod(word.c_str(), &end);
  return end == word.c_str() + word.size();
}

// The command's word on the line: the first word that is not an option (the only options
// before it are the program's --config FILE, --help and --version), or "".
std::string CommandWord(const std::vector<std::string>& args, size_t& at) {
  for (at = 0; at < args.size(); ++at) {
    const std::string& a = args[at];
    if (a == "--config") {
      ++at;
      continue;
    }
    if (!a.empty() && a[0] == '-') continue;
    return a;
  }
  return "";
}

std::vector<std::string> CommandNames(CLI::App& app) {
  std::vector<std::string> names;
  for (const CLI::App* sub : app.get_subcommands({})) names.push_back(sub->get_name());
  return names;
}

std::vector<std::string> LongOptions(const CLI::App& sub) {
  std::vector<std::string> names;
  for (const CLI::Option* opt : sub.get_options())
    for (const std::string& l : opt->get_lnames()) names.push_back("--" + l);
  return names;
}

// The first word after the command that names no option of it (nor the program's), with
// a suggestion; "" if every option word is known.
std::string UnknownOption(const CLI::App& app, const CLI::App& sub,
                          const std::vector<std::string>& args, size_t command_at) {
  for (size_t i = command_at + 1; i < args.size(); ++i) {
    const std::string& a = args[i];
    if (a == "--") break;
    if (IsValueWord(a)) continue;
    const std::string name = a.substr(0, a.find('='));
    if (sub.get_option_no_throw(name) != nullptr || app.get_option_no_throw(name) != nullptr)
      continue;
    const std::string near = Closest(name, LongOptions(sub));
    return fmt::format("unknown option '{}'{}", name,
                       near.empty() ? "" : fmt::format("; did you mean '{}'?", near));
  }
  return "";
}

// CLI11's "The following arguments were not expected: c b a" lists the words last first.
std::string UnexpectedWords(const std::string& what) {
  const size_t colon = what.find(": ");
  if (colon == std::string::npos) return what;
  std::vector<std::string> words;
  size_t at = colon + 2;
  while (at < what.size()) {
    const size_t space = what.find(' ', at);
    const size_t stop = space == std::string::npos ? what.size() : space;
    if (stop > at) words.push_back(what.substr(at, stop - at));
    at = stop + 1;
  }
  std::reverse(words.begin(), words.end());
  std::string joined;
  for (const std::string& w : words) joined += (joined.empty() ? "'" : " '") + w + "'";
  return fmt::format("unexpected argument{} {}", words.size() == 1 ? "" : "s", joined);
}

}  // namespace

std::string Closest(const std::string& word, const std::vector<std::string>& candidates) {
  std::string best;
  size_t best_distance = 3;
  for (const std::string& c : candidates) {
    const size_t d = EditDistance(word, c);
    if (d < best_distance && d < word.size()) {
      best_distance = d;
      best = c;
    }
  }
  return best;
}

int ReportParseError(CLI::App& app, const CLI::ParseError& e,
                     const std::vector<std::string>& args) {
  if (e.get_exit_code() == 0) {  // --help, --help-all, --version
    app.exit(e);
    return 0;
  }
  size_t at = 0;
  const std::string word = CommandWord(args, at);
  CLI::App* sub = nullptr;
  for (CLI::App* s : app.get_subcommands({}))
    if (s->get_name() == word) sub = s;
  if (sub == nullptr) {
    const std::vector<std::string> names = CommandNames(app);
    std::string list;
    for (const std::string& n : names) list += (list.empty() ? "" : ", ") + n;
    std::string message;
    if (word.empty()) {
      message = dynamic_cast<const CLI::RequiredError*>(&e) != nullptr
                    ? fmt::format("a command is required: {}", list)
                    : e.what();
    } else {
      const std::string near = Closest(word, names);
      message = fmt::format("unknown command '{}'{}; the commands are {}", word,
                            near.empty() ? "" : fmt::format(" (did you mean '{}'?)", near), list);
    }
    PrintErr("endocp: error: {}\nRun 'endocp --help' for what each command does.\n", message);
    return 2;
  }
  std::string message;
  if (dynamic_cast<const CLI::ExtrasError*>(&e) != nullptr) {
    message = UnknownOption(app, *sub, args, at);
    if (message.empty()) message = UnexpectedWords(e.what());
  } else {
    message = e.what();
  }
  PrintErr("endocp {}: error: {}\nRun 'endocp {} --help' for its options.\n", word, message, word);
  return 2;
}

}  // namespace endocp::cli
