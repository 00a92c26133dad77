// A small command-line parser for sub-command tools: --key value, --key=value and --flag.
#pragma once

#include <map>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"

namespace mapalign::tools {

/// Parsed options of one sub-command.
class Args {
 public:
  /// Parses argv[first..]; `flags` are the options that take no value, `valued` those that take
  /// one. Errors: INVALID_ARGUMENT for an unknown option, a missing value or a positional argument.
  static absl::StatusOr<Args> Parse(int argc, char** argv, int first,
                                    const std::set<std::string>& valued,
                                    const std::set<std::string>& flags);

  /// True when --name was given.
  bool Has(const std::string& name) const;
  /// The value of --name, or nullopt.
  std::optional<std::string> Get(const std::string& name) const;
  /// The value of --name parsed as a number; `fallback` when absent. INVALID_ARGUMENT when not a
  /// finite number.
  absl::StatusOr<double> GetDouble(const std::string& name, double fallback) const;
  /// --name as "a,b,c": exactly `n` finite comma-separated numbers. INVALID_ARGUMENT naming the
  /// flag otherwise, or when absent.
  absl::StatusOr<std::vector<double>> GetNumbers(const std::string& name, std::size_t n) const;
  /// As GetDouble, for integers (INVALID_ARGUMENT when not an integer in range).
  absl::StatusOr<long long> GetInt(const std::string& name, long long fallback) const;

 private:
  std::map<std::string, std::string> values_;
  std::set<std::string> flags_;
};

/// The environment variable `name` when it is set and not empty, else nullopt: the fallback of a
/// connection flag (MAPALIGN_SERVER, MAPALIGN_TOKEN_FILE) that the command line overrides.
std::optional<std::string> EnvValue(const char* name);

/// The help of one command of `usage` (a text with a "commands:" list whose entries start with
/// "  NAME " and continue on deeper-indented lines, then a blank line and the general part):
/// "usage: PROGRAM COMMAND [options]", the command's entry, "example:" with `example`, and the
/// general part. Empty when `usage` lists no such command.
std::string CommandHelp(absl::string_view usage, absl::string_view program,
                        absl::string_view command, absl::string_view example);

}  // namespace mapalign::tools
