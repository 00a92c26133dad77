#include "proto/wire.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <utility>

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

void AppendPointBytes(PointsView points, std::size_t begin, std::size_t end, std::string* out) {
  end = std::min(end, points.size());
  if (begin >= end) return;
  const std::size_t at = out->size();
  out->resize(at + (end - begin) * kBytesPerPoint);
  char* p = out->data() + at;
  for (std::size_t i = begin; i < end; ++i, p += kBytesPerPoint) {
    const Eigen::Vector3f q = points[i];
    PutFloat(q.x(), p);
    PutFloat(q.y(), p + 4);
    PutFloat(q.z(), p + 8);
  }
}

Eigen::Vector3f DecodePoint(const char* bytes) {
  return {GetFloat(bytes), GetFloat(bytes + 4), GetFloat(bytes + 8)};
}

v1::CloudHeader MakeCloudHeader(PointsView cloud) {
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

bool ForEachChunk(PointsView cloud, std::size_t chunk_points,
                  const std::function<bool(std::string&& bytes)>& emit) {
  chunk_points = std::max<std::size_t>(1, chunk_points);
  for (std::size_t i = 0; i < cloud.size(); i += chunk_points) {
    std::string buf;
    AppendPointBytes(cloud, i, i + chunk_points, &buf);
    if (!emit(std::move(buf))) return false;
  }
  return true;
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

void HypothesisToProto(const Hypothesis& h, v1::Hypothesis* p) {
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
  p->set_settled(h.settled);
  if (h.has_covariance) {
    for (int r = 0; r < 6; ++r) {
      for (int c = 0; c < 6; ++c) p->add_covariance(h.covariance(r, c));
    }
  }
}

absl::StatusOr<Hypothesis> HypothesisFromProto(const v1::Hypothesis& p) {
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
  h.settled = p.settled();
  if (p.covariance_size() == 36) {
    for (int k = 0; k < 36; ++k) h.covariance(k / 6, k % 6) = p.covariance(k);
    h.has_covariance = h.covariance.allFinite();
    if (!h.has_covariance) return absl::InvalidArgumentError("hypothesis: non-finite covariance");
  } else if (p.covariance_size() != 0) {
    return absl::InvalidArgumentError("hypothesis: covariance needs 36 numbers");
  }
  return h;
}

absl::StatusOr<std::vector<Hypothesis>> HypothesesFromProto(
    const google::protobuf::RepeatedPtrField<v1::Hypothesis>& ps) {
  std::vector<Hypothesis> out;
  out.reserve(static_cast<std::size_t>(ps.size()));
  for (const v1::Hypothesis& p : ps) {
    auto h = HypothesisFromProto(p);
    if (!h.ok()) return h.status();
    out.push_back(*h);
  }
  return out;
}

void AlignRequestToProto(const AlignRequest& r, v1::AlignParams* out) {
  if (r.submap_gravity) {
    out->mutable_gravity()->set_x(r.submap_gravity->x());
    out->mutable_gravity()->set_y(r.submap_gravity->y());
    out->mutable_gravity()->set_z(r.submap_gravity->z());
  }
  if (r.prior) {
    out->mutable_prior()->mutable_position()->set_x(r.prior->position.x());
    out->mutable_prior()->mutable_position()->set_y(r.prior->position.y());
    out->mutable_prior()->mutable_position()->set_z(r.prior->position.z());
    out->mutable_prior()->set_radius(r.prior->radius);
  }
}

void TimingsToProto(const StageTimings& t, v1::StageTimings* pt) {
  pt->set_preprocessing(t.preprocessing);
  pt->set_keypoints(t.keypoints);
  pt->set_descriptors(t.descriptors);
  pt->set_matching(t.matching);
  pt->set_estimation(t.estimation);
  pt->set_refinement(t.refinement);
  pt->set_total(t.total);
}

StageTimings TimingsFromProto(const v1::StageTimings& t) {
  StageTimings r;
  r.preprocessing = t.preprocessing();
  r.keypoints = t.keypoints();
  r.descriptors = t.descriptors();
  r.matching = t.matching();
  r.estimation = t.estimation();
  r.refinement = t.refinement();
  r.total = t.total();
  return r;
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
