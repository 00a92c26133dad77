# What both ends of a connection need and nothing else: TLS credentials from PEM files (server and
# client) and bearer tokens from files. No server code and no point-cloud library, so that the
# robot-side client library can depend on it.
mapalign_library(NAME net
  SOURCES tls.cc token.cc
  PUBLIC_DEPS gRPC::grpc++ absl::statusor
  PRIVATE_DEPS OpenSSL::SSL OpenSSL::Crypto absl::strings)
