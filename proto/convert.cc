#include "proto/convert.h"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <utility>

#include "absl/strings/str_cat.h"

namespace mapalign::wire {

absl::Status CheckCloudGeometry(const Cloud& cloud, double max_abs, bool require_area,
                                double min_spread) {
  if (cloud.empty()) return absl::OkStatus();
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  double far = 0.0;
  for (const PointT& p : cloud) {
    far = std::max({far, std::abs(double{p.x}), std::abs(double{p.y}), std::abs(double{p.z})});
    mean += p.getVector3fMap().cast<double>();
  }
  if (max_abs > 0 && !(far <= max_abs)) {
    return WithReason(absl::InvalidArgumentError(absl::StrCat(
                          "a coordinate of ", far, " m exceeds the server's limit of ", max_abs,
                          " m: recentre far-from-origin clouds (subtract an offset in double) "
                          "before sending")),
                      reason::kBadPoints);
  }
  if (!require_area) return absl::OkStatus();
  mean /= static_cast<double>(cloud.size());
  Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
  for (const PointT& p : cloud) {
    const Eigen::Vector3d d = p.getVector3fMap().cast<double>() - mean;
    cov += d * d.transpose();
  }
  cov /= static_cast<double>(cloud.size());
  // Eigenvalues in increasing order: the middle one is the spread across the main axis.
  const Eigen::Vector3d ev = Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(cov).eigenvalues();
  if (!(ev(1) >= min_spread * min_spread)) {
    return WithReason(absl::InvalidArgumentError(absl::StrCat(
                          "the cloud has no area: its ", cloud.size(),
                          " points are all identical or on one line (nothing to register)")),
                      reason::kBadPoints);
  }
  return absl::OkStatus();
}

absl::StatusOr<PointStreamReceiver> PointStreamReceiver::Start(const v1::CloudHeader& header,
                                                               std::size_t max_points) {
  StreamLimits limits;
  limits.max_points = max_points;
  limits.max_abs_coordinate = 0.0;
  return Start(header, limits);
}

absl::StatusOr<PointStreamReceiver> PointStreamReceiver::Start(const v1::CloudHeader& header,
                                                               const StreamLimits& limits) {
  const std::size_t max_points = limits.max_points;
  if (header.layout() != v1::POINT_LAYOUT_UNSPECIFIED &&
      header.layout() != v1::POINT_LAYOUT_XYZ_F32_LE) {
    return WithReason(
        absl::InvalidArgumentError(absl::StrCat("unknown point layout ", header.layout())),
        reason::kMalformedStream);
  }
  if (header.point_count() == 0) {
    return WithReason(absl::InvalidArgumentError("the cloud has no points"), reason::kBadPoints);
  }
  if (header.point_count() > max_points) {
    // Permanent (no RetryInfo): the same request is refused again.
    return WithReason(absl::ResourceExhaustedError(
                          absl::StrCat("the cloud has ", header.point_count(),
                                       " points; this server accepts at most ", max_points)),
                      reason::kTooManyPoints, {{"limit", absl::StrCat(max_points)}});
  }
  PointStreamReceiver r;
  r.limits_ = limits;
  r.expected_ = header.point_count();
  r.expected_checksum_ = header.checksum_fnv1a64();
  r.cloud_ = std::make_shared<Cloud>();
  // Reserve at most ~16 MiB up front: a header alone must not commit memory for a map that may
  // never arrive; larger clouds grow as their chunks come.
  r.cloud_->reserve(std::min<std::size_t>(r.expected_, std::size_t{1} << 20));
  return r;
}

absl::Status PointStreamReceiver::Add(std::string_view bytes) {
  if (++chunks_ > limits_.max_chunks) {
    return WithReason(
        absl::ResourceExhaustedError(absl::StrCat("more than ", limits_.max_chunks,
                                                  " chunks in one stream: send larger chunks")),
        reason::kTooManyChunks, {{"limit", absl::StrCat(limits_.max_chunks)}});
  }
  if (bytes.size() % kBytesPerPoint != 0) {
    return WithReason(
        absl::InvalidArgumentError(absl::StrCat("a chunk of ", bytes.size(),
                                                " bytes holds a partial point (12 bytes each)")),
        reason::kMalformedStream);
  }
  const std::size_t n = bytes.size() / kBytesPerPoint;
  if (n > expected_ - received_points()) {
    return WithReason(absl::InvalidArgumentError(
                          absl::StrCat("more points than the header announced (", expected_, ")")),
                      reason::kMalformedStream);
  }
  checksum_ = Fnv1a64(bytes, checksum_);
  const char* p = bytes.data();
  for (std::size_t i = 0; i < n; ++i, p += kBytesPerPoint) {
    const Eigen::Vector3f v = DecodePoint(p);
    const PointT pt(v.x(), v.y(), v.z());
    if (std::isfinite(pt.x) && std::isfinite(pt.y) && std::isfinite(pt.z)) {
      cloud_->push_back(pt);
    } else {
      ++dropped_;
    }
  }
  return absl::OkStatus();
}

absl::StatusOr<CloudPtr> PointStreamReceiver::Finish(std::size_t* dropped) {
  if (received_points() != expected_) {
    return WithReason(
        absl::InvalidArgumentError(absl::StrCat("the header announced ", expected_, " points but ",
                                                received_points(), " arrived")),
        reason::kMalformedStream);
  }
  if (checksum_ != expected_checksum_) {
    return WithReason(
        absl::DataLossError("checksum mismatch: the point bytes were altered in transit"),
        reason::kBadChecksum);
  }
  if (cloud_->empty()) {
    return WithReason(absl::InvalidArgumentError("the cloud has no finite point (all NaN or Inf)"),
                      reason::kBadPoints);
  }
  if (absl::Status s = CheckCloudGeometry(*cloud_, limits_.max_abs_coordinate, limits_.require_area,
                                          limits_.min_spread);
      !s.ok()) {
    return s;
  }
  if (dropped != nullptr) *dropped = dropped_;
  cloud_->width = static_cast<std::uint32_t>(cloud_->size());
  cloud_->height = 1;
  cloud_->is_dense = true;
  return cloud_;
}

void ResultToProto(const AlignResult& result, v1::AlignResponse* out) {
  out->clear_hypotheses();
  for (const Hypothesis& h : result.hypotheses) HypothesisToProto(h, out->add_hypotheses());
  TimingsToProto(result.timings_ms, out->mutable_timings_ms());
  const AlignDiagnostics& d = result.diagnostics;
  v1::AlignDiagnostics* pd = out->mutable_diagnostics();
  pd->set_submap_points(d.submap_points);
  pd->set_voxel_points(d.voxel_points);
  pd->set_keypoints(d.keypoints);
  pd->set_descriptors(d.descriptors);
  pd->set_correspondences(d.correspondences);
  pd->set_candidates(d.candidates);
  pd->set_gravity_estimated(d.gravity_estimated);
  pd->set_gravity_tilt_deg(d.gravity_tilt * 180.0 / M_PI);
  pd->set_grid_candidates(d.grid_candidates);
  pd->set_grid_refined(d.grid_refined);
  pd->set_overlap_distance(d.overlap_distance);
  pd->set_least_above_top(d.least_above_top);
  pd->set_descriptors_skipped(d.descriptors_skipped);
  pd->set_submap_vertical_share(d.submap_vertical_share);
}

absl::StatusOr<AlignResult> ResultFromProto(const v1::AlignResponse& response) {
  auto hypotheses = HypothesesFromProto(response.hypotheses());
  if (!hypotheses.ok()) return hypotheses.status();
  AlignResult r;
  r.hypotheses = std::move(*hypotheses);
  r.timings_ms = TimingsFromProto(response.timings_ms());
  r.diagnostics = DiagnosticsFromProto(response.diagnostics());
  return r;
}

AlignDiagnostics DiagnosticsFromProto(const v1::AlignDiagnostics& d) {
  AlignDiagnostics r;
  r.submap_points = d.submap_points();
  r.voxel_points = d.voxel_points();
  r.keypoints = d.keypoints();
  r.descriptors = d.descriptors();
  r.correspondences = d.correspondences();
  r.candidates = d.candidates();
  r.gravity_estimated = d.gravity_estimated();
  r.gravity_tilt = d.gravity_tilt_deg() * M_PI / 180.0;
  r.grid_candidates = d.grid_candidates();
  r.grid_refined = d.grid_refined();
  r.overlap_distance = d.overlap_distance();
  r.least_above_top = d.least_above_top();
  r.descriptors_skipped = d.descriptors_skipped();
  r.submap_vertical_share = d.submap_vertical_share();
  return r;
}

absl::StatusOr<AlignRequest> AlignRequestFromProto(const v1::AlignParams& p,
                                                   const Eigen::Vector3d& map_offset) {
  AlignRequest r;
  if (p.has_gravity()) {
    r.submap_gravity = Eigen::Vector3d(p.gravity().x(), p.gravity().y(), p.gravity().z());
  }
  if (p.has_prior()) {
    const auto& q = p.prior();
    PositionPrior prior;
    prior.position =
        Eigen::Vector3d(q.position().x(), q.position().y(), q.position().z()) - map_offset;
    prior.radius = q.radius();
    r.prior = prior;
  }
  if (absl::Status s = ValidateAlignRequest(r); !s.ok()) return s;
  return r;
}

v1::Estimator EstimatorToProto(EstimatorKind kind) {
  switch (kind) {
    case EstimatorKind::kRansac:
      return v1::ESTIMATOR_RANSAC;
    case EstimatorKind::kFgr:
      return v1::ESTIMATOR_FGR;
    case EstimatorKind::kClique:
      return v1::ESTIMATOR_CLIQUE;
  }
  return v1::ESTIMATOR_UNSPECIFIED;
}

absl::StatusOr<std::optional<CrossViewMode>> GridModeFromProto(const v1::AlignParams& params) {
  switch (params.grid_mode()) {
    case v1::GRID_MODE_UNSPECIFIED:
      return std::nullopt;
    case v1::GRID_MODE_AUTO:
      return CrossViewMode::kAuto;
    case v1::GRID_MODE_ONLY:
      return CrossViewMode::kOnly;
    case v1::GRID_MODE_OFF:
      return CrossViewMode::kOff;
    default:
      return absl::InvalidArgumentError(
          absl::StrCat("unknown grid_mode ", static_cast<int>(params.grid_mode())));
  }
}

absl::StatusOr<std::optional<EstimatorKind>> EstimatorFromProto(const v1::AlignParams& params) {
  std::optional<EstimatorKind> by_name;
  if (!params.estimator().empty()) {
    auto kind = ParseEstimatorKind(params.estimator());
    if (!kind.ok()) return kind.status();
    by_name = *kind;
  }
  std::optional<EstimatorKind> by_enum;
  switch (params.estimator_kind()) {
    case v1::ESTIMATOR_UNSPECIFIED:
      break;
    case v1::ESTIMATOR_RANSAC:
      by_enum = EstimatorKind::kRansac;
      break;
    case v1::ESTIMATOR_FGR:
      by_enum = EstimatorKind::kFgr;
      break;
    case v1::ESTIMATOR_CLIQUE:
      by_enum = EstimatorKind::kClique;
      break;
    default:
      return absl::InvalidArgumentError(
          absl::StrCat("unknown estimator_kind ", static_cast<int>(params.estimator_kind())));
  }
  if (by_name && by_enum && *by_name != *by_enum) {
    return absl::InvalidArgumentError(
        absl::StrCat("estimator '", params.estimator(), "' and estimator_kind ",
                     v1::Estimator_Name(params.estimator_kind()), " name different estimators"));
  }
  return by_enum ? by_enum : by_name;
}

}  // namespace mapalign::wire
