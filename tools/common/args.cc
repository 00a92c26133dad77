#include "tools/common/args.h"

#include <cerrno>
#include <cmath>
#include <cstdlib>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"

namespace mapalign::tools {

absl::StatusOr<Args> Args::Parse(int argc, char** argv, int first,
                                 const std::set<std::string>& valued,
                                 const std::set<std::string>& flags) {
  Args a;
  for (int i = first; i < argc; ++i) {
    std::string arg = argv[i];
    if (arg.rfind("--", 0) != 0) {
      return absl::InvalidArgumentError(absl::StrCat("unexpected argument '", arg, "'"));
    }
    std::string key = arg.substr(2);
    std::optional<std::string> value;
    if (const auto eq = key.find('='); eq != std::string::npos) {
      value = key.substr(eq + 1);
      key = key.substr(0, eq);
    }
    if (flags.count(key) != 0) {
      if (value) return absl::InvalidArgumentError(absl::StrCat("--", key, " takes no value"));
      a.flags_.insert(key);
    } else if (valued.count(key) != 0) {
      if (!value) {
        if (i + 1 >= argc)
          return absl::InvalidArgumentError(absl::StrCat("--", key, " needs a value"));
        value = argv[++i];
      }
      a.values_[key] = *value;
    } else {
      return absl::InvalidArgumentError(absl::StrCat("unknown option --", key));
    }
  }
  return a;
}

bool Args::Has(const std::string& name) const {
  return flags_.count(name) != 0 || values_.count(name) != 0;
}

std::optional<std::string> Args::Get(const std::string& name) const {
  const auto it = values_.find(name);
  if (it == values_.end()) return std::nullopt;
  return it->second;
}

absl::StatusOr<double> Args::GetDouble(const std::string& name, double fallback) const {
  const auto v = Get(name);
  if (!v) return fallback;
  char* end = nullptr;
  errno = 0;
  const double d = std::strtod(v->c_str(), &end);
  if (v->empty() || *end != '\0' || errno != 0 || !std::isfinite(d)) {
    return absl::InvalidArgumentError(absl::StrCat("--", name, ": not a number: '", *v, "'"));
  }
  return d;
}

absl::StatusOr<std::vector<double>> Args::GetNumbers(const std::string& name, std::size_t n) const {
  const auto text = Get(name);
  if (!text) return absl::InvalidArgumentError(absl::StrCat("--", name, " is required"));
  std::vector<double> out;
  for (const absl::string_view part : absl::StrSplit(*text, ',')) {
    double v = 0.0;
    if (!absl::SimpleAtod(part, &v) || !std::isfinite(v)) {
      return absl::InvalidArgumentError(
          absl::StrCat("--", name, ": '", *text, "' is not ", n, " comma-separated numbers"));
    }
    out.push_back(v);
  }
  if (out.size() != n) {
    return absl::InvalidArgumentError(
        absl::StrCat("--", name, ": expected ", n, " comma-separated numbers, got '", *text, "'"));
  }
  return out;
}

absl::StatusOr<long long> Args::GetInt(const std::string& name, long long fallback) const {
  const auto v = Get(name);
  if (!v) return fallback;
  char* end = nullptr;
  errno = 0;
  const long long n = std::strtoll(v->c_str(), &end, 10);
  if (v->empty() || *end != '\0' || errno != 0) {
    return absl::InvalidArgumentError(absl::StrCat("--", name, ": not an integer: '", *v, "'"));
  }
  return n;
}

std::optional<std::string> EnvValue(const char* name) {
  const char* v = std::getenv(name);
  if (v == nullptr || *v == '\0') return std::nullopt;
  return std::string(v);
}

std::string CommandHelp(absl::string_view usage, absl::string_view program,
                        absl::string_view command, absl::string_view example) {
  const std::vector<absl::string_view> lines = absl::StrSplit(usage, '\n');
  // A command's entry: "  NAME" then spaces (or the end of the line), at indentation 2.
  const auto is_entry = [](absl::string_view l) {
    return l.size() > 2 && l[0] == ' ' && l[1] == ' ' && l[2] != ' ';
  };
  std::size_t begin = lines.size();
  for (std::size_t i = 0; i < lines.size(); ++i) {
    const absl::string_view l = lines[i];
    if (!is_entry(l) || l.substr(2, command.size()) != command) continue;
    const std::size_t after = 2 + command.size();
    if (after == l.size() || l[after] == ' ') {
      begin = i;
      break;
    }
  }
  if (begin == lines.size()) return "";
  std::size_t end = begin + 1;  // continuation lines: deeper indented
  while (end < lines.size() && lines[end].size() > 2 && lines[end].substr(0, 3) == "   ") ++end;
  // The general part: what follows the blank line that ends the list of commands.
  std::size_t general = end;
  while (general < lines.size() && !lines[general].empty()) ++general;
  std::string out = absl::StrCat("usage: ", program, " ", command, " [options]\n\n");
  for (std::size_t i = begin; i < end; ++i) absl::StrAppend(&out, lines[i], "\n");
  absl::StrAppend(&out, "\nexample:\n  ", example, "\n");
  for (std::size_t i = general; i < lines.size(); ++i) {
    absl::StrAppend(&out, lines[i], i + 1 < lines.size() ? "\n" : "");
  }
  return out;
}

}  // namespace mapalign::tools
