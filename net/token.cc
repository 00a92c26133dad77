#include "net/token.h"

#include <cctype>
#include <fstream>

#include "absl/strings/str_cat.h"

namespace mapalign::net {

absl::StatusOr<std::string> ReadTokenFile(const std::string& path) {
  std::ifstream f(path);
  std::string token;
  if (!f || !std::getline(f, token)) {
    return absl::InvalidArgumentError(absl::StrCat("cannot read a token from ", path));
  }
  while (!token.empty() && std::isspace(static_cast<unsigned char>(token.back()))) {
    token.pop_back();
  }
  return token;
}

}  // namespace mapalign::net
