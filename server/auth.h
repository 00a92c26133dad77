// Caller identity for mapalign-server: bearer tokens from a token file, each naming a robot (or an
// operator) and a role, checked per RPC by the handlers (Authorize) so the health service stays
// open and every handler decides what it needs.
//
// Token file format (one entry a line; blank lines and lines starting with '#' are ignored):
//
//     <token> <robot_id> <role>
//
// token: 16-256 printable ASCII characters, no spaces (e.g. `openssl rand -hex 32`); each token
// once in the file. robot_id: 1-64 of [A-Za-z0-9._-]. role: `robot` (Align, Localize, list and
// read maps and fused maps) or `operator` (everything a robot may do, plus LoadMap, UploadMap and
// deleting maps). Clients send `authorization: Bearer <token>` metadata.
#pragma once

#include <grpcpp/server_context.h>

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"

namespace mapalign::server {

/// What a caller may do; kOperator may do everything kRobot may.
enum class Role { kRobot = 0, kOperator = 1 };

/// "robot" / "operator".
const char* RoleName(Role role);

/// Who made a call, as established by its token.
struct Caller {
  std::string robot_id;  ///< from the token file; "anonymous" when tokens are off
  Role role = Role::kRobot;
};

inline constexpr std::size_t kMinTokenLength = 16;
inline constexpr std::size_t kMaxTokenLength = 256;

/// The token table. Only SHA-256 digests of the tokens are kept; a lookup compares the digest of
/// the presented token with every entry in constant time (no early exit, CRYPTO_memcmp), so
/// neither the position of a match nor the length of a common prefix shows in the timing.
class TokenTable {
 public:
  /// Parses a token file's text. Errors: INVALID_ARGUMENT naming the first bad line (wrong number
  /// of fields, a token too short/long or with non-printable characters, a bad robot id, an
  /// unknown role, a duplicate token) or an empty table.
  static absl::StatusOr<TokenTable> Parse(absl::string_view text);
  /// Reads and parses `path`. Errors: NOT_FOUND when it cannot be read, else as Parse.
  static absl::StatusOr<TokenTable> Load(const std::string& path);

  /// The caller a token belongs to. Errors: UNAUTHENTICATED for an unknown token.
  absl::StatusOr<Caller> Lookup(absl::string_view token) const;
  std::size_t size() const { return entries_.size(); }

 private:
  struct Entry {
    std::array<std::uint8_t, 32> digest;
    Caller caller;
  };
  std::vector<Entry> entries_;
};

/// The token of `authorization: Bearer <token>` metadata. Errors: UNAUTHENTICATED when the header
/// is missing, not a Bearer credential, or longer than kMaxTokenLength.
absl::StatusOr<std::string> BearerToken(const grpc::ServerContextBase& ctx);

/// Decides per call whether the caller may do what the handler needs. With no table (tokens off,
/// only with --insecure) every caller is an anonymous operator.
class Authenticator {
 public:
  /// `tokens` null: authentication off.
  explicit Authenticator(const TokenTable* tokens) : tokens_(tokens) {}

  /// The caller of `ctx` if it may act as `needed`. Errors: UNAUTHENTICATED for a missing,
  /// malformed or unknown token; PERMISSION_DENIED when its role is below `needed`.
  absl::StatusOr<Caller> Authorize(const grpc::ServerContextBase& ctx, Role needed) const;
  bool enabled() const { return tokens_ != nullptr; }

 private:
  const TokenTable* tokens_;
};

}  // namespace mapalign::server
