// The wire contract's plain-data conversions (mapalign.v1 protobuf, grpc::Status <-> core/types):
// point bytes and checksums, poses, hypotheses, timings and statuses. No point-cloud library, so
// that the robot-side client links it; proto/convert.h adds the conversions of core pipeline types
// for the server and the tools.
#pragma once

#include <grpcpp/support/status.h>

#include <Eigen/Geometry>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <string>
#include <string_view>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/types/alignment.h"
#include "core/types/points.h"
#include "core/util/hash.h"
#include "mapalign/v1/mapalign.pb.h"
#include "proto/errors.h"

namespace mapalign::wire {

inline constexpr std::size_t kBytesPerPoint = 12;  ///< x, y, z little-endian float32
/// Points per chunk that keep a chunk just under 64 KiB.
inline constexpr std::size_t kDefaultChunkPoints = 65536 / kBytesPerPoint;
using mapalign::kFnv1a64Offset;

/// FNV-1a 64 of `bytes` (core/util/hash.h), continuing from `h` (start with kFnv1a64Offset).
inline std::uint64_t Fnv1a64(std::string_view bytes, std::uint64_t h = kFnv1a64Offset) {
  return mapalign::Fnv1a64(bytes.data(), bytes.size(), h);
}

/// Appends points [begin, end) of `points` to `out` as little-endian float32 xyz.
void AppendPointBytes(PointsView points, std::size_t begin, std::size_t end, std::string* out);

/// The point whose 12 little-endian float32 bytes start at `bytes`.
Eigen::Vector3f DecodePoint(const char* bytes);

/// A header announcing all of `points` (count and checksum of their bytes).
v1::CloudHeader MakeCloudHeader(PointsView points);

/// Calls `emit` with consecutive chunks of at most `chunk_points` points covering `points`; stops
/// early when `emit` returns false (returns false then).
bool ForEachChunk(PointsView points, std::size_t chunk_points,
                  const std::function<bool(std::string&& bytes)>& emit);

/// Row-major 16 numbers of a transform.
void PoseToProto(const Eigen::Isometry3d& T, google::protobuf::RepeatedField<double>* out);

/// A transform from 16 row-major numbers. Errors: INVALID_ARGUMENT when not 16 finite numbers of a
/// rigid transform (orthonormal rotation, last row 0 0 0 1).
absl::StatusOr<Eigen::Isometry3d> PoseFromProto(const google::protobuf::RepeatedField<double>& m);

/// `h` on the wire.
void HypothesisToProto(const Hypothesis& h, v1::Hypothesis* out);

/// The hypothesis carried by `p`. Errors: INVALID_ARGUMENT for a malformed pose or covariance.
absl::StatusOr<Hypothesis> HypothesisFromProto(const v1::Hypothesis& p);

/// Every hypothesis of `ps`, in order. Errors: those of HypothesisFromProto.
absl::StatusOr<std::vector<Hypothesis>> HypothesesFromProto(
    const google::protobuf::RepeatedPtrField<v1::Hypothesis>& ps);

/// The request's gravity and prior on the wire, into `out` (the rest of AlignParams is left as
/// it is; the prior's position stays in the map file's frame). The inverse, which also validates
/// and moves the prior into the map's frame, is AlignRequestFromProto (proto/convert.h).
void AlignRequestToProto(const AlignRequest& r, v1::AlignParams* out);

/// `t` on the wire.
void TimingsToProto(const StageTimings& t, v1::StageTimings* out);

/// The timings carried by `t`.
StageTimings TimingsFromProto(const v1::StageTimings& t);

/// The one conversion of a server status to the wire: canonical codes are the same numbers on
/// both sides, the message is kept, and the ErrorInfo / RetryInfo payloads (proto/errors.h; an
/// ErrorInfo with DefaultReason when there is none) become the serialized google.rpc.Status of the
/// `grpc-status-details-bin` trailer.
grpc::Status ToGrpcStatus(const absl::Status& status);
/// The inverse on the client: code, message, and the details back as payloads (ErrorReason,
/// RetryDelay of proto/errors.h read them).
absl::Status FromGrpcStatus(const grpc::Status& status);

}  // namespace mapalign::wire
