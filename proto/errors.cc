#include "proto/errors.h"

#include <google/protobuf/duration.pb.h>

#include <algorithm>

#include "absl/strings/cord.h"
#include "absl/strings/str_cat.h"
#include "google/rpc/error_details.pb.h"
#include "google/rpc/status.pb.h"

namespace mapalign::wire {
namespace {

std::optional<google::rpc::ErrorInfo> GetErrorInfo(const absl::Status& status) {
  auto p = status.GetPayload(kErrorInfoTypeUrl);
  if (!p) return std::nullopt;
  google::rpc::ErrorInfo info;
  if (!info.ParseFromString(std::string(*p))) return std::nullopt;
  return info;
}

}  // namespace

absl::Status WithReason(absl::Status status, absl::string_view reason,
                        const std::map<std::string, std::string>& metadata) {
  if (status.ok()) return status;
  google::rpc::ErrorInfo info;
  info.set_reason(std::string(reason));
  info.set_domain(kErrorDomain);
  for (const auto& [k, v] : metadata) (*info.mutable_metadata())[k] = v;
  status.SetPayload(kErrorInfoTypeUrl, absl::Cord(info.SerializeAsString()));
  return status;
}

absl::Status WithRetryDelay(absl::Status status, std::chrono::milliseconds delay) {
  if (status.ok()) return status;
  google::rpc::RetryInfo retry;
  const long long ms = std::max<long long>(0, delay.count());
  retry.mutable_retry_delay()->set_seconds(ms / 1000);
  retry.mutable_retry_delay()->set_nanos(static_cast<int>((ms % 1000) * 1000000));
  status.SetPayload(kRetryInfoTypeUrl, absl::Cord(retry.SerializeAsString()));
  return status;
}

absl::Status BusyError(absl::string_view message, absl::string_view reason,
                       std::chrono::milliseconds delay) {
  return WithRetryDelay(WithReason(absl::ResourceExhaustedError(message), reason), delay);
}

std::string ErrorReason(const absl::Status& status) {
  auto info = GetErrorInfo(status);
  return info ? info->reason() : std::string();
}

std::map<std::string, std::string> ErrorMetadata(const absl::Status& status) {
  std::map<std::string, std::string> out;
  if (auto info = GetErrorInfo(status)) {
    for (const auto& [k, v] : info->metadata()) out[k] = v;
  }
  return out;
}

std::optional<std::chrono::milliseconds> RetryDelay(const absl::Status& status) {
  auto p = status.GetPayload(kRetryInfoTypeUrl);
  if (!p) return std::nullopt;
  google::rpc::RetryInfo retry;
  if (!retry.ParseFromString(std::string(*p))) return std::nullopt;
  const auto& d = retry.retry_delay();
  if (d.seconds() < 0 || d.nanos() < 0) return std::chrono::milliseconds(0);
  return std::chrono::milliseconds(d.seconds() * 1000 + d.nanos() / 1000000);
}

std::string DefaultReason(absl::StatusCode code) {
  std::string name = absl::StatusCodeToString(code);
  for (char& c : name) c = (c == ' ' || c == '-') ? '_' : c;
  return name;
}

std::string StatusDetailsBin(const absl::Status& status) {
  if (status.ok()) return {};
  google::rpc::Status s;
  s.set_code(static_cast<int>(status.code()));
  s.set_message(std::string(status.message()));
  auto* info = s.add_details();
  info->set_type_url(kErrorInfoTypeUrl);
  if (auto p = status.GetPayload(kErrorInfoTypeUrl)) {
    info->set_value(std::string(*p));
  } else {
    google::rpc::ErrorInfo fallback;
    fallback.set_reason(DefaultReason(status.code()));
    fallback.set_domain(kErrorDomain);
    info->set_value(fallback.SerializeAsString());
  }
  if (auto p = status.GetPayload(kRetryInfoTypeUrl)) {
    auto* retry = s.add_details();
    retry->set_type_url(kRetryInfoTypeUrl);
    retry->set_value(std::string(*p));
  }
  return s.SerializeAsString();
}

void AddStatusDetails(absl::string_view details_bin, absl::Status* status) {
  if (details_bin.empty() || status->ok()) return;
  google::rpc::Status s;
  if (!s.ParseFromArray(details_bin.data(), static_cast<int>(details_bin.size()))) return;
  for (const auto& any : s.details()) {
    if (any.type_url() == kErrorInfoTypeUrl || any.type_url() == kRetryInfoTypeUrl) {
      status->SetPayload(any.type_url(), absl::Cord(any.value()));
    }
  }
}

std::string DetailsText(const absl::Status& status) {
  std::string out;
  if (auto info = GetErrorInfo(status)) {
    absl::StrAppend(&out, "reason=", info->reason());
    std::map<std::string, std::string> sorted(info->metadata().begin(), info->metadata().end());
    for (const auto& [k, v] : sorted) absl::StrAppend(&out, " ", k, "=", v);
  }
  if (auto d = RetryDelay(status)) {
    absl::StrAppend(&out, out.empty() ? "" : " ", "retry_after_ms=", d->count());
  }
  return out;
}

}  // namespace mapalign::wire
