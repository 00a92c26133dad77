#include "server/service_context.h"

#include <spdlog/spdlog.h>

#include "absl/strings/str_cat.h"
#include "proto/errors.h"

namespace mapalign::server {

std::string ServiceContext::RequestId(const grpc::CallbackServerContext* ctx,
                                      const std::string& given) {
  if (!given.empty()) return given.substr(0, 128);
  if (ctx != nullptr) {
    const auto& md = ctx->client_metadata();
    auto it = md.find("x-request-id");
    if (it != md.end() && it->second.size() > 0) {
      return std::string(it->second.data(), std::min<std::size_t>(it->second.size(), 128));
    }
  }
  return absl::StrCat("req-", next_request.fetch_add(1));
}

absl::Status ServiceContext::Authorize(const grpc::ServerContextBase* ctx, Role needed,
                                       Caller* caller) const {
  if (auth == nullptr) {
    return absl::InternalError("the server has no authenticator (not started through Server)");
  }
  if (ctx == nullptr) return absl::UnauthenticatedError("no call context");
  auto c = auth->Authorize(*ctx, needed);
  if (!c.ok()) return c.status();
  if (caller != nullptr) *caller = std::move(*c);
  return absl::OkStatus();
}

RpcRecord::RpcRecord(ServiceContext* svc, std::string method, std::string request_id)
    : svc_(svc),
      method_(std::move(method)),
      request_id_(std::move(request_id)),
      start_(std::chrono::steady_clock::now()) {
  svc_->metrics->InFlight(+1);
}

double RpcRecord::elapsed_ms() const {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start_)
      .count();
}

const absl::Status& RpcRecord::Done(const absl::Status& status) {
  if (done_.exchange(true)) return status_;
  status_ = status;
  const double ms = elapsed_ms();
  svc_->metrics->InFlight(-1);
  svc_->metrics->RequestDone(method_, status.code(), ms / 1000.0);
  if (status.ok()) {
    spdlog::info("rpc={} request_id={} code=OK ms={:.1f}", method_, request_id_, ms);
  } else {
    spdlog::warn("rpc={} request_id={} code={} ms={:.1f} error=\"{}\"", method_, request_id_,
                 absl::StatusCodeToString(status.code()), ms, std::string(status.message()));
  }
  return status_;
}

absl::Status NotFusionOwner(const ServerOptions& options, const std::string& map_id,
                            const std::string& what_to_do) {
  std::map<std::string, std::string> metadata = {{"map_id", map_id}};
  auto owner = options.fusion_owners.find(map_id);
  if (owner != options.fusion_owners.end()) metadata["owner"] = owner->second;
  return wire::WithReason(
      absl::FailedPreconditionError(absl::StrCat(
          "this replica does not own the fused map of '", map_id, "' (--fusion-maps): ", what_to_do,
          owner != options.fusion_owners.end() ? absl::StrCat(", ", owner->second) : std::string(),
          " (docs/deployment.md)")),
      wire::reason::kNotFusionOwner, metadata);
}

v1::MapInfo MapInfoToProto(const MapSnapshot& m) {
  v1::MapInfo p;
  p.set_map_id(m.id);
  switch (m.state) {
    case MapState::kLoading:
      p.set_state(v1::MAP_STATE_LOADING);
      break;
    case MapState::kReady:
      p.set_state(v1::MAP_STATE_READY);
      break;
    case MapState::kFailed:
      p.set_state(v1::MAP_STATE_FAILED);
      break;
  }
  p.set_progress(m.progress);
  p.set_error(m.error);
  p.set_source(m.source);
  p.set_from_cache(m.from_cache);
  p.set_cache_path(m.cache_path);
  if (m.state == MapState::kReady) {
    p.set_preset(m.info.preset);
    p.set_voxel_size(m.info.voxel_size);
    p.set_content_hash(m.info.content_hash);
    p.set_input_points(m.info.input_points);
    p.set_voxel_points(m.info.voxel_points);
    p.set_keypoints(m.info.keypoints);
    p.set_descriptors(m.info.descriptors);
    p.set_build_ms(m.info.build_timings.total);
    p.set_load_ms(m.load_ms);
  }
  p.set_offset_x(m.offset.x());
  p.set_offset_y(m.offset.y());
  p.set_offset_z(m.offset.z());
  return p;
}

}  // namespace mapalign::server
