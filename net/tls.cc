#include "net/tls.h"

#include <openssl/bio.h>
#include <openssl/evp.h>
#include <openssl/pem.h>
#include <openssl/x509.h>

#include <fstream>
#include <sstream>

#include "absl/strings/str_cat.h"

namespace mapalign::tls {
namespace {

constexpr std::size_t kMaxPemBytes = 1 << 20;

struct BioFree {
  void operator()(BIO* b) const { BIO_free(b); }
};
struct X509Free {
  void operator()(X509* x) const { X509_free(x); }
};
struct KeyFree {
  void operator()(EVP_PKEY* k) const { EVP_PKEY_free(k); }
};

std::unique_ptr<BIO, BioFree> MemBio(const std::string& pem) {
  return std::unique_ptr<BIO, BioFree>(BIO_new_mem_buf(pem.data(), static_cast<int>(pem.size())));
}

// The first certificate of a PEM chain, checked to parse.
absl::StatusOr<std::unique_ptr<X509, X509Free>> FirstCert(const std::string& pem,
                                                          const std::string& path) {
  auto bio = MemBio(pem);
  std::unique_ptr<X509, X509Free> cert(PEM_read_bio_X509(bio.get(), nullptr, nullptr, nullptr));
  if (cert == nullptr) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": not a PEM certificate"));
  }
  return cert;
}

// Checks that `key_pem` is a private key matching the first certificate of `cert_pem`.
absl::Status CheckPair(const std::string& cert_pem, const std::string& cert_path,
                       const std::string& key_pem, const std::string& key_path) {
  auto cert = FirstCert(cert_pem, cert_path);
  if (!cert.ok()) return cert.status();
  auto bio = MemBio(key_pem);
  std::unique_ptr<EVP_PKEY, KeyFree> key(
      PEM_read_bio_PrivateKey(bio.get(), nullptr, nullptr, nullptr));
  if (key == nullptr) {
    return absl::InvalidArgumentError(
        absl::StrCat(key_path, ": not an unencrypted PEM private key"));
  }
  if (X509_check_private_key(cert->get(), key.get()) != 1) {
    return absl::InvalidArgumentError(
        absl::StrCat(key_path, " does not match the certificate ", cert_path));
  }
  return absl::OkStatus();
}

}  // namespace

absl::StatusOr<std::string> ReadSmallFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::NotFoundError(absl::StrCat("cannot read ", path));
  std::string out;
  char buf[8192];
  while (in.read(buf, sizeof(buf)) || in.gcount() > 0) {
    out.append(buf, static_cast<std::size_t>(in.gcount()));
    if (out.size() > kMaxPemBytes) {
      return absl::InvalidArgumentError(absl::StrCat(path, ": larger than 1 MiB"));
    }
  }
  return out;
}

absl::StatusOr<std::shared_ptr<grpc::ServerCredentials>> MakeServerCredentials(
    const TlsFiles& files) {
  if (files.cert.empty() != files.key.empty()) {
    return absl::InvalidArgumentError("--tls-cert and --tls-key go together");
  }
  if (files.cert.empty()) {
    if (!files.client_ca.empty()) {
      return absl::InvalidArgumentError("--tls-client-ca needs --tls-cert and --tls-key");
    }
    return absl::InvalidArgumentError("no TLS certificate given");
  }
  auto cert = ReadSmallFile(files.cert);
  if (!cert.ok()) return cert.status();
  auto key = ReadSmallFile(files.key);
  if (!key.ok()) return key.status();
  if (absl::Status s = CheckPair(*cert, files.cert, *key, files.key); !s.ok()) return s;
  grpc::SslServerCredentialsOptions o(GRPC_SSL_DONT_REQUEST_CLIENT_CERTIFICATE);
  o.pem_key_cert_pairs.push_back({*key, *cert});
  if (!files.client_ca.empty()) {
    auto ca = ReadSmallFile(files.client_ca);
    if (!ca.ok()) return ca.status();
    if (auto c = FirstCert(*ca, files.client_ca); !c.ok()) return c.status();
    o.pem_root_certs = *ca;
    o.client_certificate_request = GRPC_SSL_REQUEST_AND_REQUIRE_CLIENT_CERTIFICATE_AND_VERIFY;
  }
  auto creds = grpc::SslServerCredentials(o);
  if (creds == nullptr) return absl::InvalidArgumentError("gRPC refused the TLS credentials");
  return creds;
}

absl::StatusOr<std::shared_ptr<grpc::ChannelCredentials>> MakeChannelCredentials(
    const ClientTlsFiles& files) {
  if (files.cert.empty() != files.key.empty()) {
    return absl::InvalidArgumentError("--cert and --key go together");
  }
  grpc::SslCredentialsOptions o;
  if (!files.ca.empty()) {
    auto ca = ReadSmallFile(files.ca);
    if (!ca.ok()) return ca.status();
    if (auto c = FirstCert(*ca, files.ca); !c.ok()) return c.status();
    o.pem_root_certs = *ca;
  }
  if (!files.cert.empty()) {
    auto cert = ReadSmallFile(files.cert);
    if (!cert.ok()) return cert.status();
    auto key = ReadSmallFile(files.key);
    if (!key.ok()) return key.status();
    if (absl::Status s = CheckPair(*cert, files.cert, *key, files.key); !s.ok()) return s;
    o.pem_cert_chain = *cert;
    o.pem_private_key = *key;
  }
  auto creds = grpc::SslCredentials(o);
  if (creds == nullptr) return absl::InvalidArgumentError("gRPC refused the TLS credentials");
  return creds;
}

}  // namespace mapalign::tls
