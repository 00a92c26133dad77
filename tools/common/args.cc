#include "tools/common/args.h"

#include <cerrno>
#include <cmath>
#include <cstdlib>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"

namespace mapalign::tools {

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

}  // namespace mapalign::tools
