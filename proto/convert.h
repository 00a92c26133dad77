// Where the wire types (mapalign.v1 protobuf) meet the core pipeline's types (PCL clouds,
// AlignResult, estimator kinds): the server's point receiver and the result conversions. The plain
// data (point bytes, poses, hypotheses, statuses) is in proto/wire.h, which this includes.
#pragma once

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
#include "mapalign/v1/mapalign.pb.h"
#include "proto/wire.h"

namespace mapalign::wire {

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

/// Hypotheses, timings and diagnostics of `result` into `out` (other fields untouched).
void ResultToProto(const AlignResult& result, v1::AlignResponse* out);

/// The core result carried by `response`. Errors: INVALID_ARGUMENT for a malformed pose.
absl::StatusOr<AlignResult> ResultFromProto(const v1::AlignResponse& response);

/// The diagnostics carried by `d`.
AlignDiagnostics DiagnosticsFromProto(const v1::AlignDiagnostics& d);

/// The request part of `params` (gravity; the prior moved into the index's frame, whose origin
/// lies at `map_offset` in the map file's frame). Errors: INVALID_ARGUMENT as ValidateAlignRequest.
absl::StatusOr<AlignRequest> AlignRequestFromProto(const v1::AlignParams& params,
                                                   const Eigen::Vector3d& map_offset);

/// The wire enum of `kind`.
v1::Estimator EstimatorToProto(EstimatorKind kind);

/// The estimator `params` asks for: estimator_kind, else the `estimator` name, else none (the
/// preset's). Errors: INVALID_ARGUMENT for an unknown name or enum value, or for a name and an enum
/// that differ.
absl::StatusOr<std::optional<EstimatorKind>> EstimatorFromProto(const v1::AlignParams& params);

/// The cross-view mode `params` asks for, or none (the preset's). Errors: INVALID_ARGUMENT for an
/// unknown enum value.
absl::StatusOr<std::optional<CrossViewMode>> GridModeFromProto(const v1::AlignParams& params);

}  // namespace mapalign::wire
