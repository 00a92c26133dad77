#include "proto/convert.h"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <cstring>

#include "absl/strings/str_cat.h"

namespace mapalign::wire {
namespace {

// The wire is little-endian; on a big-endian host the bytes of each float are swapped.
constexpr bool kHostLittleEndian = __BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__;

void PutFloat(float v, char* out) {
  std::memcpy(out, &v, 4);
  if constexpr (!kHostLittleEndian) {
    std::swap(out[0], out[3]);
    std::swap(out[1], out[2]);
  }
}

float GetFloat(const char* in) {
  char b[4] = {in[0], in[1], in[2], in[3]};
  if constexpr (!kHostLittleEndian) {
    std::swap(b[0], b[3]);
    std::swap(b[1], b[2]);
  }
  float v;
  std::memcpy(&v, b, 4);
  return v;
}

}  // namespace

void AppendPointBytes(const Cloud& cloud, std::size_t begin, std::size_t end, std::string* out) {
  end = std::min(end, cloud.size());
  if (begin >= end) return;
  const std::size_t at = out->size();
  out->resize(at + (end - begin) * kBytesPerPoint);
  char* p = out->data() + at;
  for (std::size_t i = begin; i < end; ++i, p += kBytesPerPoint) {
    PutFloat(cloud[i].x, p);
    PutFloat(cloud[i].y, p + 4);
    PutFloat(cloud[i].z, p + 8);
  }
}

v1::CloudHeader MakeCloudHeader(const Cloud& cloud) {
  v1::CloudHeader h;
  h.set_point_count(cloud.size());
  h.set_layout(v1::POINT_LAYOUT_XYZ_F32_LE);
  std::uint64_t sum = kFnv1a64Offset;
  std::string buf;
  for (std::size_t i = 0; i < cloud.size(); i += kDefaultChunkPoints) {
    buf.clear();
    AppendPointBytes(cloud, i, i + kDefaultChunkPoints, &buf);
    sum = Fnv1a64(buf, sum);
  }
  h.set_checksum_fnv1a64(sum);
  return h;
}

bool ForEachChunk(const Cloud& cloud, std::size_t chunk_points,
                  const std::function<bool(std::string&& bytes)>& emit) {
  chunk_points = std::max<std::size_t>(1, chunk_points);
  for (std::size_t i = 0; i < cloud.size(); i += chunk_points) {
    std::string buf;
    AppendPointBytes(cloud, i, i + chunk_points, &buf);
    if (!emit(std::move(buf))) return false;
  }
  return true;
}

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
    const PointT pt(GetFloat(p), GetFloat(p + 4), GetFloat(p + 8));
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

void PoseToProto(const Eigen::Isometry3d& T, google::protobuf::RepeatedField<double>* out) {
  out->Clear();
  out->Reserve(16);
  for (int r = 0; r < 4; ++r) {
    for (int c = 0; c < 4; ++c) out->Add(T.matrix()(r, c));
  }
}

absl::StatusOr<Eigen::Isometry3d> PoseFromProto(const google::protobuf::RepeatedField<double>& m) {
  if (m.size() != 16) {
    return absl::InvalidArgumentError(absl::StrCat("a pose has 16 numbers, got ", m.size()));
  }
  Eigen::Matrix4d M;
  for (int i = 0; i < 16; ++i) {
    if (!std::isfinite(m.Get(i)))
      return absl::InvalidArgumentError("a pose has a non-finite number");
    M(i / 4, i % 4) = m.Get(i);
  }
  const Eigen::Matrix3d R = M.topLeftCorner<3, 3>();
  if ((R * R.transpose() - Eigen::Matrix3d::Identity()).norm() > 1e-4 || R.determinant() < 0 ||
      M.row(3).cwiseAbs().head<3>().maxCoeff() > 1e-9 || std::abs(M(3, 3) - 1.0) > 1e-9) {
    return absl::InvalidArgumentError("a pose is not a rigid transform");
  }
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.matrix() = M;
  return T;
}

void ResultToProto(const AlignResult& result, v1::AlignResponse* out) {
  out->clear_hypotheses();
  for (const Hypothesis& h : result.hypotheses) {
    v1::Hypothesis* p = out->add_hypotheses();
    PoseToProto(h.T_map_submap, p->mutable_t_map_submap());
    p->set_confidence(h.confidence);
    p->set_inliers(h.inliers);
    p->set_fitness(h.fitness);
    p->set_rmse(h.rmse);
    p->set_structure(h.structure);
    p->set_agreement(h.agreement);
    p->set_source(h.from_grid ? v1::HYPOTHESIS_SOURCE_GRID : v1::HYPOTHESIS_SOURCE_DESCRIPTORS);
    p->set_grid_score(h.grid_score);
    p->set_plane_fitness(h.plane_fitness);
    p->set_above_top(h.above_top);
    p->set_above_top_support(h.above_top_support);
    if (h.has_covariance) {
      for (int r = 0; r < 6; ++r) {
        for (int c = 0; c < 6; ++c) p->add_covariance(h.covariance(r, c));
      }
    }
  }
  const StageTimings& t = result.timings_ms;
  v1::StageTimings* pt = out->mutable_timings_ms();
  pt->set_preprocessing(t.preprocessing);
  pt->set_keypoints(t.keypoints);
  pt->set_descriptors(t.descriptors);
  pt->set_matching(t.matching);
  pt->set_estimation(t.estimation);
  pt->set_refinement(t.refinement);
  pt->set_total(t.total);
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
}

absl::StatusOr<AlignResult> ResultFromProto(const v1::AlignResponse& response) {
  AlignResult r;
  for (const v1::Hypothesis& p : response.hypotheses()) {
    auto T = PoseFromProto(p.t_map_submap());
    if (!T.ok()) return T.status();
    Hypothesis h;
    h.T_map_submap = *T;
    h.confidence = p.confidence();
    h.inliers = p.inliers();
    h.fitness = p.fitness();
    h.rmse = p.rmse();
    h.structure = p.structure();
    h.agreement = p.agreement();
    h.from_grid = p.source() == v1::HYPOTHESIS_SOURCE_GRID;
    h.grid_score = p.grid_score();
    h.plane_fitness = p.plane_fitness();
    h.above_top = p.above_top();
    h.above_top_support = p.above_top_support();
    if (p.covariance_size() == 36) {
      for (int k = 0; k < 36; ++k) h.covariance(k / 6, k % 6) = p.covariance(k);
      h.has_covariance = h.covariance.allFinite();
      if (!h.has_covariance) return absl::InvalidArgumentError("hypothesis: non-finite covariance");
    } else if (p.covariance_size() != 0) {
      return absl::InvalidArgumentError("hypothesis: covariance needs 36 numbers");
    }
    r.hypotheses.push_back(h);
  }
  const v1::StageTimings& t = response.timings_ms();
  r.timings_ms.preprocessing = t.preprocessing();
  r.timings_ms.keypoints = t.keypoints();
  r.timings_ms.descriptors = t.descriptors();
  r.timings_ms.matching = t.matching();
  r.timings_ms.estimation = t.estimation();
  r.timings_ms.refinement = t.refinement();
  r.timings_ms.total = t.total();
  const v1::AlignDiagnostics& d = response.diagnostics();
  r.diagnostics.submap_points = d.submap_points();
  r.diagnostics.voxel_points = d.voxel_points();
  r.diagnostics.keypoints = d.keypoints();
  r.diagnostics.descriptors = d.descriptors();
  r.diagnostics.correspondences = d.correspondences();
  r.diagnostics.candidates = d.candidates();
  r.diagnostics.gravity_estimated = d.gravity_estimated();
  r.diagnostics.gravity_tilt = d.gravity_tilt_deg() * M_PI / 180.0;
  r.diagnostics.grid_candidates = d.grid_candidates();
  r.diagnostics.grid_refined = d.grid_refined();
  r.diagnostics.overlap_distance = d.overlap_distance();
  r.diagnostics.least_above_top = d.least_above_top();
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

grpc::Status ToGrpcStatus(const absl::Status& status) {
  if (status.ok()) return grpc::Status::OK;
  // The details (ErrorInfo, RetryInfo) go in the grpc-status-details-bin trailer.
  return grpc::Status(static_cast<grpc::StatusCode>(static_cast<int>(status.code())),
                      std::string(status.message()), StatusDetailsBin(status));
}

absl::Status FromGrpcStatus(const grpc::Status& status) {
  if (status.ok()) return absl::OkStatus();
  absl::Status s(static_cast<absl::StatusCode>(static_cast<int>(status.error_code())),
                 status.error_message());
  AddStatusDetails(status.error_details(), &s);
  return s;
}

}  // namespace mapalign::wire
