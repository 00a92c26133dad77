// The options one command was given (tools/common/cli.h fills it) and their typed reading.
#pragma once

#include <map>
#include <optional>
#include <set>
#include <string>
#include <utility>
#include <vector>

#include "absl/status/statusor.h"

namespace mapalign::tools {

/// The options of one command as given: values by name (without "--") and flags.
class Args {
 public:
  /// Records --name VALUE (a later Set of the same name replaces it).
  void Set(const std::string& name, std::string value) { values_[name] = std::move(value); }
  /// Records the flag --name.
  void SetFlag(const std::string& name) { flags_.insert(name); }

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

}  // namespace mapalign::tools
