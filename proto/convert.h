// The one place where wire types (mapalign.v1 protobuf, grpc::Status) meet core types; shared by
// server and client so both sides encode points, checksums, poses and statuses the same way.
#pragma once

#include <grpcpp/support/status.h>

#include <Eigen/Geometry>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <string_view>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/cloud/cloud_types.h"
#include "core/pipeline/aligner.h"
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

/// Appends points [begin, end) of `cloud` to `out` as little-endian float32 xyz.
void AppendPointBytes(const Cloud& cloud, std::size_t begin, std::size_t end, std::string* out);

/// A header announcing all of `cloud` (count and checksum of its bytes).
v1::CloudHeader MakeCloudHeader(const Cloud& cloud);

/// Calls `emit` with consecutive chunks of at most `chunk_points` points covering `cloud`; stops
/// early when `emit` returns false (returns false then).
bool ForEachChunk(const Cloud& cloud, std::size_t chunk_points,
                  const std::function<bool(std::string&& bytes)>& emit);

/// What a receiver accepts from one stream (hostile input: every count is bounded).
struct StreamLimits {
  std::size_t max_points = 0;  ///< points the header may announce (required, > 0)
  std::size_t max_chunks = std::size_t{1} << 32;  ///< Add calls (empty chunks count too)
  double max_abs_coordinate = 1e6;  ///< [m] largest |x|,|y|,|z| of a finite point; 0: no limit
  /// Refuse a cloud whose points all lie on one line or one spot (no area: nothing to register).
  bool require_area = false;
  double min_spread = 1e-3;  ///< [m] second principal standard deviation below which there is none
};

/// Why `cloud` cannot be registered: INVALID_ARGUMENT when a coordinate exceeds `max_abs` (0: no
/// limit) or, with `require_area`, all points are collinear or identical (spread below
/// `min_spread` [m] across the main axis). OK otherwise (also for an empty cloud).
absl::Status CheckCloudGeometry(const Cloud& cloud, double max_abs, bool require_area,
                                double min_spread = 1e-3);

/// Receives a point stream announced by a CloudHeader and checks it. Not thread-safe.
class PointStreamReceiver {
 public:
  /// Errors: INVALID_ARGUMENT for no points or an unknown layout; RESOURCE_EXHAUSTED when the
  /// header announces more than `max_points`.
  static absl::StatusOr<PointStreamReceiver> Start(const v1::CloudHeader& header,
                                                   std::size_t max_points);
  /// As above with every limit of `limits`.
  static absl::StatusOr<PointStreamReceiver> Start(const v1::CloudHeader& header,
                                                   const StreamLimits& limits);

  /// Adds one chunk. Errors: INVALID_ARGUMENT when it holds a partial point or more points than
  /// announced; RESOURCE_EXHAUSTED past `max_chunks` chunks.
  absl::Status Add(std::string_view bytes);

  /// The finite points, once every announced point arrived. Errors: INVALID_ARGUMENT for a wrong
  /// count, no finite point (NaN-only), an absurd coordinate or (require_area) a cloud without
  /// area; DATA_LOSS for a checksum mismatch. `dropped` gets the non-finite count.
  absl::StatusOr<CloudPtr> Finish(std::size_t* dropped = nullptr);

  std::size_t expected_points() const { return expected_; }
  std::size_t received_points() const { return cloud_->size() + dropped_; }

 private:
  PointStreamReceiver() = default;
  std::size_t expected_ = 0;
  std::uint64_t expected_checksum_ = 0;
  std::uint64_t checksum_ = kFnv1a64Offset;
  std::size_t dropped_ = 0;
  std::size_t chunks_ = 0;
  StreamLimits limits_;
  CloudPtr cloud_;
};

/// Row-major 16 numbers of a transform.
void PoseToProto(const Eigen::Isometry3d& T, google::protobuf::RepeatedField<double>* out);

/// A transform from 16 row-major numbers. Errors: INVALID_ARGUMENT when not 16 finite numbers of a
/// rigid transform (orthonormal rotation, last row 0 0 0 1).
absl::StatusOr<Eigen::Isometry3d> PoseFromProto(const google::protobuf::RepeatedField<double>& m);

/// Hypotheses, timings and diagnostics of `result` into `out` (other fields untouched).
void ResultToProto(const AlignResult& result, v1::AlignResponse* out);

/// The core result carried by `response`. Errors: INVALID_ARGUMENT for a malformed pose.
absl::StatusOr<AlignResult> ResultFromProto(const v1::AlignResponse& response);

/// The wire enum of `kind`.
v1::Estimator EstimatorToProto(EstimatorKind kind);

/// The estimator `params` asks for: estimator_kind, else the `estimator` name, else none (the
/// preset's). Errors: INVALID_ARGUMENT for an unknown name or enum value, or for a name and an enum
/// that differ.
absl::StatusOr<std::optional<EstimatorKind>> EstimatorFromProto(const v1::AlignParams& params);

/// The one conversion of a server status to the wire: canonical codes are the same numbers on
/// both sides, the message is kept, and the ErrorInfo / RetryInfo payloads (proto/errors.h; an
/// ErrorInfo with DefaultReason when there is none) become the serialized google.rpc.Status of the
/// `grpc-status-details-bin` trailer.
grpc::Status ToGrpcStatus(const absl::Status& status);
/// The inverse on the client: code, message, and the details back as payloads (ErrorReason,
/// RetryDelay of proto/errors.h read them).
absl::Status FromGrpcStatus(const grpc::Status& status);

}  // namespace mapalign::wire
