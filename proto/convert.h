// The one place where wire types (mapalign.v1 protobuf, grpc::Status) meet core types; shared by
// server and client so both sides encode points, checksums, poses and statuses the same way.
#pragma once

#include <grpcpp/support/status.h>

#include <Eigen/Geometry>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <string>
#include <string_view>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/cloud/cloud_types.h"
#include "core/pipeline/aligner.h"
#include "mapalign/v1/mapalign.pb.h"

namespace mapalign::wire {

inline constexpr std::size_t kBytesPerPoint = 12;  ///< x, y, z little-endian float32
/// Points per chunk that keep a chunk just under 64 KiB.
inline constexpr std::size_t kDefaultChunkPoints = 65536 / kBytesPerPoint;
inline constexpr std::uint64_t kFnv1a64Offset = 14695981039346656037ULL;

/// FNV-1a 64 of `bytes`, continuing from `h` (start with kFnv1a64Offset).
std::uint64_t Fnv1a64(std::string_view bytes, std::uint64_t h = kFnv1a64Offset);

/// Appends points [begin, end) of `cloud` to `out` as little-endian float32 xyz.
void AppendPointBytes(const Cloud& cloud, std::size_t begin, std::size_t end, std::string* out);

/// A header announcing all of `cloud` (count and checksum of its bytes).
v1::CloudHeader MakeCloudHeader(const Cloud& cloud);

/// Calls `emit` with consecutive chunks of at most `chunk_points` points covering `cloud`; stops
/// early when `emit` returns false (returns false then).
bool ForEachChunk(const Cloud& cloud, std::size_t chunk_points,
                  const std::function<bool(std::string&& bytes)>& emit);

/// Receives a point stream announced by a CloudHeader and checks it. Not thread-safe.
class PointStreamReceiver {
 public:
  /// Errors: INVALID_ARGUMENT for no points or an unknown layout; RESOURCE_EXHAUSTED when the
  /// header announces more than `max_points`.
  static absl::StatusOr<PointStreamReceiver> Start(const v1::CloudHeader& header,
                                                   std::size_t max_points);

  /// Adds one chunk. Errors: INVALID_ARGUMENT when it holds a partial point or more points than
  /// announced.
  absl::Status Add(std::string_view bytes);

  /// The finite points, once every announced point arrived. Errors: INVALID_ARGUMENT for a wrong
  /// count, a checksum mismatch or no finite point (NaN-only). `dropped` gets the non-finite count.
  absl::StatusOr<CloudPtr> Finish(std::size_t* dropped = nullptr);

  std::size_t expected_points() const { return expected_; }
  std::size_t received_points() const { return cloud_->size() + dropped_; }

 private:
  PointStreamReceiver() = default;
  std::size_t expected_ = 0;
  std::uint64_t expected_checksum_ = 0;
  std::uint64_t checksum_ = kFnv1a64Offset;
  std::size_t dropped_ = 0;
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

/// Canonical codes are the same numbers on both sides; the message is kept.
grpc::Status ToGrpcStatus(const absl::Status& status);
absl::Status FromGrpcStatus(const grpc::Status& status);

}  // namespace mapalign::wire
