#include "server/auth.h"

#include <openssl/crypto.h>
#include <openssl/sha.h>

#include <fstream>
#include <set>
#include <sstream>

#include "absl/strings/ascii.h"
#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "proto/errors.h"

namespace mapalign::server {
namespace {

std::array<std::uint8_t, 32> Sha256(absl::string_view s) {
  std::array<std::uint8_t, 32> d{};
  SHA256(reinterpret_cast<const unsigned char*>(s.data()), s.size(), d.data());
  return d;
}

bool ValidTokenChars(absl::string_view t) {
  for (char c : t) {
    if (c <= 0x20 || c >= 0x7f) return false;  // printable ASCII, no space
  }
  return true;
}

bool ValidRobotId(absl::string_view id) {
  if (id.empty() || id.size() > 64) return false;
  for (char c : id) {
    if (!absl::ascii_isalnum(static_cast<unsigned char>(c)) && c != '.' && c != '_' && c != '-') {
      return false;
    }
  }
  return true;
}

}  // namespace

const char* RoleName(Role role) { return role == Role::kOperator ? "operator" : "robot"; }

absl::StatusOr<TokenTable> TokenTable::Parse(absl::string_view text) {
  TokenTable table;
  std::set<std::array<std::uint8_t, 32>> seen;
  int line_no = 0;
  for (absl::string_view line : absl::StrSplit(text, '\n')) {
    ++line_no;
    auto bad = [line_no](absl::string_view why) {
      return absl::InvalidArgumentError(absl::StrCat("token file line ", line_no, ": ", why));
    };
    if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
    const absl::string_view trimmed = absl::StripAsciiWhitespace(line);
    if (trimmed.empty() || trimmed.front() == '#') continue;
    const std::vector<absl::string_view> fields =
        absl::StrSplit(trimmed, absl::ByAnyChar(" \t"), absl::SkipEmpty());
    if (fields.size() != 3) {
      return bad(absl::StrCat("expected 'TOKEN ROBOT_ID ROLE' (3 fields), got ", fields.size()));
    }
    const absl::string_view token = fields[0], id = fields[1], role = fields[2];
    if (token.size() < kMinTokenLength || token.size() > kMaxTokenLength) {
      return bad(absl::StrCat("a token has ", kMinTokenLength, " to ", kMaxTokenLength,
                              " characters, this one ", token.size()));
    }
    if (!ValidTokenChars(token)) return bad("a token is printable ASCII without spaces");
    if (!ValidRobotId(id)) return bad("a robot id is 1-64 of [A-Za-z0-9._-]");
    Entry e;
    if (role == "robot") {
      e.caller.role = Role::kRobot;
    } else if (role == "operator") {
      e.caller.role = Role::kOperator;
    } else {
      return bad(
          "the role is 'robot' or 'operator'");  // the value is not echoed: it may be a token
    }
    e.digest = Sha256(token);
    if (!seen.insert(e.digest).second) return bad("this token appears twice");
    e.caller.robot_id = std::string(id);
    table.entries_.push_back(std::move(e));
  }
  if (table.entries_.empty()) return absl::InvalidArgumentError("the token file has no token");
  return table;
}

absl::StatusOr<TokenTable> TokenTable::Load(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::NotFoundError(absl::StrCat("cannot read the token file ", path));
  std::ostringstream ss;
  ss << in.rdbuf();
  auto t = Parse(ss.str());
  if (!t.ok()) {
    return absl::Status(t.status().code(), absl::StrCat(path, ": ", t.status().message()));
  }
  return t;
}

absl::StatusOr<Caller> TokenTable::Lookup(absl::string_view token) const {
  const std::array<std::uint8_t, 32> d = Sha256(token);
  // Every entry is compared (no early exit) and the match is selected without a branch on the
  // secret, so the time does not depend on which entry (if any) matched.
  std::size_t match = entries_.size();
  for (std::size_t i = 0; i < entries_.size(); ++i) {
    const int differs = CRYPTO_memcmp(d.data(), entries_[i].digest.data(), d.size()) != 0;
    const std::size_t mask = static_cast<std::size_t>(differs) - 1;  // all ones when equal
    match = (i & mask) | (match & ~mask);
  }
  if (match == entries_.size()) {
    return wire::WithReason(absl::UnauthenticatedError("unknown token"), wire::reason::kBadToken);
  }
  return entries_[match].caller;
}

absl::StatusOr<std::string> BearerToken(const grpc::ServerContextBase& ctx) {
  const auto& md = ctx.client_metadata();
  auto it = md.find("authorization");
  if (it == md.end()) {
    return wire::WithReason(
        absl::UnauthenticatedError("no credentials: send 'authorization: Bearer <token>' metadata"),
        wire::reason::kNoToken);
  }
  absl::string_view v(it->second.data(), it->second.size());
  constexpr absl::string_view kBearer = "Bearer ";
  if (v.size() <= kBearer.size() || !absl::StartsWithIgnoreCase(v, kBearer)) {
    return wire::WithReason(
        absl::UnauthenticatedError("the authorization metadata is not 'Bearer <token>'"),
        wire::reason::kBadToken);
  }
  v.remove_prefix(kBearer.size());
  v = absl::StripAsciiWhitespace(v);
  if (v.empty() || v.size() > kMaxTokenLength) {
    return wire::WithReason(absl::UnauthenticatedError("malformed bearer token"),
                            wire::reason::kBadToken);
  }
  return std::string(v);
}

absl::StatusOr<Caller> Authenticator::Authorize(const grpc::ServerContextBase& ctx,
                                                Role needed) const {
  if (tokens_ == nullptr) return Caller{"anonymous", Role::kOperator};
  auto token = BearerToken(ctx);
  if (!token.ok()) return token.status();
  auto caller = tokens_->Lookup(*token);
  if (!caller.ok()) return caller.status();
  if (static_cast<int>(caller->role) < static_cast<int>(needed)) {
    return wire::WithReason(absl::PermissionDeniedError(absl::StrCat(
                                "'", caller->robot_id, "' has role ", RoleName(caller->role),
                                "; this call needs ", RoleName(needed))),
                            wire::reason::kRoleRequired,
                            {{"role", RoleName(caller->role)}, {"needed", RoleName(needed)}});
  }
  return caller;
}

}  // namespace mapalign::server
