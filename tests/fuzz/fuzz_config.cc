// libFuzzer target: the server's flag parser (CLI11; input split into argv at NUL and newline
// bytes) and the token file parser (the whole input as a file).
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "server/auth.h"
#include "server/options.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  auto table = mapalign::server::TokenTable::Parse(text);
  if (table.ok()) {
    if (table->size() == 0) __builtin_trap();  // Parse promises a non-empty table
    (void)table->Lookup(text);
  }
  std::vector<std::string> args = {"mapalign-server"};
  std::string cur;
  for (char c : text) {
    if (c == '\0' || c == '\n') {
      args.push_back(cur);
      cur.clear();
    } else {
      cur.push_back(c);
    }
  }
  args.push_back(cur);
  std::vector<const char*> argv;
  for (const auto& a : args) argv.push_back(a.c_str());
  bool help = false;
  // CLI11 reports errors by throwing: any exception ParseServerFlags let through would abort here.
  // Bad flags are INVALID_ARGUMENT, anything else (INTERNAL: an unexpected exception) is a bug,
  // and --help is always OK.
  auto o = mapalign::server::ParseServerFlags(static_cast<int>(argv.size()), argv.data(), &help);
  if (!o.ok() && (help || o.status().code() != absl::StatusCode::kInvalidArgument)) {
    __builtin_trap();
  }
  return 0;
}
