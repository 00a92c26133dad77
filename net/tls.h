// TLS credentials of mapalign-server and its clients (library mapalign::net, shared by both), read
// from PEM files and checked with OpenSSL first, so a wrong path, a key that does not match its
// certificate or a malformed file is a clear error at start instead of a server that fails to bind.
#pragma once

#include <grpcpp/security/credentials.h>
#include <grpcpp/security/server_credentials.h>

#include <memory>
#include <string>

#include "absl/status/statusor.h"

namespace mapalign::tls {

/// Where the server's TLS material is. All empty: plaintext.
struct TlsFiles {
  std::string cert;       ///< PEM certificate chain of the server
  std::string key;        ///< PEM private key matching `cert`
  std::string client_ca;  ///< PEM CA bundle; set: clients must present a certificate it signed
};

/// Server credentials from `files` (TLS 1.2+; with client_ca: mutual TLS, a client certificate is
/// required and verified). Errors: INVALID_ARGUMENT when cert or key is missing while the other is
/// given, when a file is not PEM, or when the key does not match the certificate; NOT_FOUND when a
/// file cannot be read.
absl::StatusOr<std::shared_ptr<grpc::ServerCredentials>> MakeServerCredentials(
    const TlsFiles& files);

/// What a client needs for a TLS channel. ca empty: the system's roots.
struct ClientTlsFiles {
  std::string ca;    ///< PEM CA bundle the server's certificate must chain to
  std::string cert;  ///< PEM client certificate (mutual TLS); with key
  std::string key;   ///< PEM client private key
};

/// Channel credentials from `files`. Errors: as MakeServerCredentials.
absl::StatusOr<std::shared_ptr<grpc::ChannelCredentials>> MakeChannelCredentials(
    const ClientTlsFiles& files);

/// The whole of a (small) text file. Errors: NOT_FOUND when it cannot be read, INVALID_ARGUMENT
/// when larger than 1 MiB.
absl::StatusOr<std::string> ReadSmallFile(const std::string& path);

}  // namespace mapalign::tls
