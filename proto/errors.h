// Machine-readable error details: google.rpc.ErrorInfo (domain "mapalign.v1", a reason, metadata)
// and google.rpc.RetryInfo ("busy, retry after this delay"), carried on absl::Status as payloads
// under their type URLs. An error gets its reason where it is made; ToGrpcStatus (convert.h) turns
// the payloads into the serialized google.rpc.Status of the `grpc-status-details-bin` trailer, and
// FromGrpcStatus turns them back into payloads on the client.
#pragma once

#include <chrono>
#include <map>
#include <optional>
#include <string>

#include "absl/status/status.h"
#include "absl/strings/string_view.h"

namespace mapalign::wire {

inline constexpr char kErrorDomain[] = "mapalign.v1";  ///< ErrorInfo.domain of every reason below
inline constexpr char kErrorInfoTypeUrl[] = "type.googleapis.com/google.rpc.ErrorInfo";
inline constexpr char kRetryInfoTypeUrl[] = "type.googleapis.com/google.rpc.RetryInfo";

/// ErrorInfo.reason values of the server's refusals (the proto's "Errors" section lists them with
/// their codes). Errors made without a reason get DefaultReason(code) at the boundary.
namespace reason {
inline constexpr char kUnknownMap[] = "UNKNOWN_MAP";              ///< NOT_FOUND; metadata map_id
inline constexpr char kMapFileNotFound[] = "MAP_FILE_NOT_FOUND";  ///< NOT_FOUND; metadata path
inline constexpr char kMapExists[] = "MAP_EXISTS";                ///< ALREADY_EXISTS; map_id
inline constexpr char kBadMapId[] = "BAD_MAP_ID";                 ///< INVALID_ARGUMENT
inline constexpr char kOutsideMapRoot[] = "OUTSIDE_MAP_ROOT";     ///< PERMISSION_DENIED
inline constexpr char kMapNotReady[] = "MAP_NOT_READY";  ///< FAILED_PRECONDITION; map_id, state
inline constexpr char kParamsMismatch[] = "PARAMS_MISMATCH";    ///< FAILED_PRECONDITION; map_id
inline constexpr char kBadParams[] = "BAD_PARAMS";              ///< INVALID_ARGUMENT
inline constexpr char kMalformedStream[] = "MALFORMED_STREAM";  ///< INVALID_ARGUMENT
inline constexpr char kBadPoints[] = "BAD_POINTS";  ///< INVALID_ARGUMENT: NaN-only, far, no area
inline constexpr char kBadChecksum[] = "BAD_CHECKSUM";         ///< DATA_LOSS
inline constexpr char kTooManyPoints[] = "TOO_MANY_POINTS";    ///< RESOURCE_EXHAUSTED; limit
inline constexpr char kTooManyChunks[] = "TOO_MANY_CHUNKS";    ///< RESOURCE_EXHAUSTED; limit
inline constexpr char kFileTooLarge[] = "FILE_TOO_LARGE";      ///< RESOURCE_EXHAUSTED; limit
inline constexpr char kQueueFull[] = "QUEUE_FULL";             ///< RESOURCE_EXHAUSTED + RetryInfo
inline constexpr char kStreamsFull[] = "STREAMS_FULL";         ///< RESOURCE_EXHAUSTED + RetryInfo
inline constexpr char kUploadsFull[] = "UPLOADS_FULL";         ///< RESOURCE_EXHAUSTED + RetryInfo
inline constexpr char kSessionsFull[] = "SESSIONS_FULL";       ///< RESOURCE_EXHAUSTED + RetryInfo
inline constexpr char kFusionBusy[] = "FUSION_BUSY";           ///< RESOURCE_EXHAUSTED + RetryInfo
inline constexpr char kWatchesFull[] = "WATCHES_FULL";         ///< RESOURCE_EXHAUSTED + RetryInfo
inline constexpr char kNotFusionOwner[] = "NOT_FUSION_OWNER";  ///< FAILED_PRECONDITION; owner
inline constexpr char kNoFusedMap[] = "NO_FUSED_MAP";          ///< FAILED_PRECONDITION; map_id
inline constexpr char kIdleTimeout[] = "IDLE_TIMEOUT";         ///< DEADLINE_EXCEEDED
inline constexpr char kStreamTooLong[] = "STREAM_TOO_LONG";    ///< DEADLINE_EXCEEDED
inline constexpr char kNoToken[] = "NO_TOKEN";                 ///< UNAUTHENTICATED
inline constexpr char kBadToken[] = "BAD_TOKEN";               ///< UNAUTHENTICATED
inline constexpr char kRoleRequired[] = "ROLE_REQUIRED";       ///< PERMISSION_DENIED; role, needed
inline constexpr char kShuttingDown[] = "SHUTTING_DOWN";       ///< UNAVAILABLE
}  // namespace reason

/// `status` with a google.rpc.ErrorInfo payload (domain kErrorDomain, `reason`, `metadata`),
/// replacing an earlier one. An OK status stays OK.
absl::Status WithReason(absl::Status status, absl::string_view reason,
                        const std::map<std::string, std::string>& metadata = {});
/// `status` with a google.rpc.RetryInfo payload: nothing was done, the call may be repeated after
/// `delay`. An OK status stays OK.
absl::Status WithRetryDelay(absl::Status status, std::chrono::milliseconds delay);
/// A "busy, retry later" refusal: RESOURCE_EXHAUSTED with `message`, ErrorInfo `reason` and
/// RetryInfo `delay`.
absl::Status BusyError(absl::string_view message, absl::string_view reason,
                       std::chrono::milliseconds delay);

/// The ErrorInfo reason of `status`; empty when it has none.
std::string ErrorReason(const absl::Status& status);
/// The ErrorInfo metadata of `status`; empty when it has none.
std::map<std::string, std::string> ErrorMetadata(const absl::Status& status);
/// The RetryInfo delay of `status`; nullopt when it has none.
std::optional<std::chrono::milliseconds> RetryDelay(const absl::Status& status);

/// The reason of an error made without one: the code's name (INVALID_ARGUMENT, INTERNAL, ...).
std::string DefaultReason(absl::StatusCode code);

/// The serialized google.rpc.Status of a non-OK `status`: code, message, its ErrorInfo
/// (DefaultReason when it has none) and its RetryInfo if any. Empty for OK.
std::string StatusDetailsBin(const absl::Status& status);
/// Adds the ErrorInfo and RetryInfo of a serialized google.rpc.Status to `status` as payloads;
/// bytes that do not parse, and other detail types, are ignored.
void AddStatusDetails(absl::string_view details_bin, absl::Status* status);

/// One line for logs and command-line tools: "reason=R key=value ... retry_after_ms=N", empty
/// when `status` has no details.
std::string DetailsText(const absl::Status& status);

}  // namespace mapalign::wire
