// Wire <-> core/types conversion of the fusion types (boxes, traversability grids), shared by
// server and client like proto/wire.h (library mapalign::wire).
#pragma once

#include <Eigen/Geometry>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/types/traversability.h"
#include "mapalign/v1/mapalign.pb.h"

namespace mapalign::wire {

/// `box` on the wire.
void BoxToProto(const Eigen::AlignedBox3d& box, v1::BoundingBox* out);

/// The box. Errors: INVALID_ARGUMENT for a non-finite coordinate or min > max on some axis.
absl::StatusOr<Eigen::AlignedBox3d> BoxFromProto(const v1::BoundingBox& box);

/// The request's limits with 0 fields replaced by the defaults. Errors: INVALID_ARGUMENT for
/// negative, non-finite or out-of-range values (ValidateTraversabilityParams).
absl::StatusOr<TraversabilityParams> TraversabilityParamsFromProto(
    const v1::TraversabilityParams& p);

/// The limits on the wire.
void TraversabilityParamsToProto(const TraversabilityParams& p, v1::TraversabilityParams* out);

/// The grid (geometry, per-cell arrays, classes, counts, version) into `out`; other fields
/// (map_id, uid, png) untouched.
void GridToProto(const TraversabilityGrid& grid, v1::GetTraversabilityResponse* out);

/// The grid carried by `r`. Errors: INVALID_ARGUMENT when the arrays do not have width x height
/// entries or a class is unknown.
absl::StatusOr<TraversabilityGrid> GridFromProto(const v1::GetTraversabilityResponse& r);

}  // namespace mapalign::wire
