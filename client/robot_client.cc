#include "client/robot_client.h"

#include <grpcpp/create_channel.h>
#include <grpcpp/security/credentials.h>

#include <thread>

#include "proto/convert.h"

namespace mapalign::client {
namespace {

using Clock = std::chrono::steady_clock;

std::size_t ChunkPoints(const RobotClientOptions& o) {
  return o.chunk_points > 0 ? o.chunk_points : wire::kDefaultChunkPoints;
}

}  // namespace

RobotClient::RobotClient(std::shared_ptr<grpc::Channel> channel, RobotClientOptions options)
    : options_(options),
      channel_(std::move(channel)),
      maps_(v1::MapService::NewStub(channel_)),
      alignment_(v1::AlignmentService::NewStub(channel_)),
      health_(grpc::health::v1::Health::NewStub(channel_)) {}

std::unique_ptr<RobotClient> RobotClient::Connect(const std::string& target,
                                                  RobotClientOptions options) {
  return std::make_unique<RobotClient>(
      grpc::CreateChannel(target, grpc::InsecureChannelCredentials()), options);
}

void RobotClient::SetDeadline(grpc::ClientContext* ctx, std::chrono::milliseconds timeout) const {
  ctx->set_deadline(std::chrono::system_clock::now() +
                    (timeout.count() > 0 ? timeout : options_.timeout));
}

absl::StatusOr<std::vector<v1::MapInfo>> RobotClient::ListMaps() {
  grpc::ClientContext ctx;
  SetDeadline(&ctx, {});
  v1::ListMapsResponse resp;
  const grpc::Status s = maps_->ListMaps(&ctx, v1::ListMapsRequest(), &resp);
  if (!s.ok()) return wire::FromGrpcStatus(s);
  return std::vector<v1::MapInfo>(resp.maps().begin(), resp.maps().end());
}

absl::StatusOr<v1::MapInfo> RobotClient::GetMapInfo(const std::string& map_id) {
  grpc::ClientContext ctx;
  SetDeadline(&ctx, {});
  v1::GetMapInfoRequest req;
  req.set_map_id(map_id);
  v1::MapInfo info;
  const grpc::Status s = maps_->GetMapInfo(&ctx, req, &info);
  if (!s.ok()) return wire::FromGrpcStatus(s);
  return info;
}

absl::StatusOr<v1::MapInfo> RobotClient::LoadMap(const std::string& map_id,
                                                 const std::string& server_path) {
  grpc::ClientContext ctx;
  SetDeadline(&ctx, {});
  v1::LoadMapRequest req;
  req.set_map_id(map_id);
  req.set_path(server_path);
  v1::MapInfo info;
  const grpc::Status s = maps_->LoadMap(&ctx, req, &info);
  if (!s.ok()) return wire::FromGrpcStatus(s);
  return info;
}

absl::StatusOr<v1::MapInfo> RobotClient::UploadMap(const std::string& map_id, const Cloud& map) {
  grpc::ClientContext ctx;
  SetDeadline(&ctx, {});
  v1::MapInfo info;
  auto writer = maps_->UploadMap(&ctx, &info);
  v1::UploadMapRequest req;
  req.mutable_header()->set_map_id(map_id);
  *req.mutable_header()->mutable_cloud() = wire::MakeCloudHeader(map);
  if (writer->Write(req)) {
    wire::ForEachChunk(map, ChunkPoints(options_), [&](std::string&& bytes) {
      v1::UploadMapRequest chunk;
      chunk.mutable_chunk()->set_points(std::move(bytes));
      return writer->Write(chunk);
    });
  }
  writer->WritesDone();
  const grpc::Status s = writer->Finish();
  if (!s.ok()) return wire::FromGrpcStatus(s);
  return info;
}

absl::StatusOr<v1::MapInfo> RobotClient::WaitForMap(const std::string& map_id,
                                                    std::chrono::milliseconds timeout) {
  const auto until = Clock::now() + timeout;
  for (;;) {
    auto info = GetMapInfo(map_id);
    if (!info.ok() || info->state() != v1::MAP_STATE_LOADING) return info;
    if (Clock::now() > until) {
      return absl::DeadlineExceededError("map '" + map_id + "' is still loading");
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
}

absl::StatusOr<AlignReply> RobotClient::Align(const std::string& map_id, const Cloud& submap,
                                              const AlignCall& call) {
  const auto t0 = Clock::now();
  grpc::ClientContext ctx;
  SetDeadline(&ctx, call.timeout);
  v1::AlignResponse resp;
  auto writer = alignment_->Align(&ctx, &resp);
  v1::AlignRequest req;
  auto* h = req.mutable_header();
  h->set_map_id(map_id);
  h->set_request_id(call.request_id);
  h->mutable_params()->set_preset(call.preset);
  h->mutable_params()->set_voxel_size(call.voxel_size);
  h->mutable_params()->set_max_hypotheses(call.max_hypotheses);
  if (call.min_confidence) h->mutable_params()->set_min_confidence(*call.min_confidence);
  if (call.seed) h->mutable_params()->set_seed(*call.seed);
  *h->mutable_cloud() = wire::MakeCloudHeader(submap);
  // A failed Write means the server has already answered (e.g. an unknown map): stop sending and
  // read its status from Finish.
  if (writer->Write(req)) {
    wire::ForEachChunk(submap, ChunkPoints(options_), [&](std::string&& bytes) {
      v1::AlignRequest chunk;
      chunk.mutable_chunk()->set_points(std::move(bytes));
      return writer->Write(chunk);
    });
  }
  writer->WritesDone();
  const grpc::Status s = writer->Finish();
  if (!s.ok()) return wire::FromGrpcStatus(s);
  auto result = wire::ResultFromProto(resp);
  if (!result.ok()) return result.status();
  AlignReply reply;
  reply.result = std::move(*result);
  reply.preset = resp.preset();
  reply.map_id = resp.map_id();
  reply.request_id = resp.request_id();
  reply.queue_ms = resp.queue_ms();
  reply.receive_ms = resp.receive_ms();
  reply.round_trip_ms = std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
  return reply;
}

absl::StatusOr<AlignReply> RobotClient::AlignFile(const std::string& map_id,
                                                  const std::string& path, const AlignCall& call,
                                                  const LoadOptions& load) {
  auto sub = LoadCloud(path, load);
  if (!sub.ok()) return sub.status();
  auto reply = Align(map_id, *sub->cloud, call);
  if (!reply.ok()) return reply;
  for (Hypothesis& hyp : reply->result.hypotheses) {
    hyp.T_map_submap = hyp.T_map_submap * Eigen::Translation3d(-sub->offset);
  }
  return reply;
}

absl::Status RobotClient::Localize(const std::string& map_id,
                                   const std::function<std::optional<LocalizeScan>()>& next_scan,
                                   const std::function<void(const LocalizeUpdate&)>& on_update,
                                   const LocalizeCall& call) {
  grpc::ClientContext ctx;
  if (call.align.timeout.count() > 0) SetDeadline(&ctx, call.align.timeout);
  auto stream = alignment_->Localize(&ctx);
  v1::LocalizeRequest start;
  auto* st = start.mutable_start();
  st->set_map_id(map_id);
  st->set_session_id(call.session_id);
  st->set_max_submap_points(call.max_submap_points);
  st->mutable_params()->set_preset(call.align.preset);
  st->mutable_params()->set_voxel_size(call.align.voxel_size);
  st->mutable_params()->set_max_hypotheses(call.align.max_hypotheses);
  if (call.align.min_confidence)
    st->mutable_params()->set_min_confidence(*call.align.min_confidence);
  if (call.align.seed) st->mutable_params()->set_seed(*call.align.seed);
  // Reads and writes of one stream may run on two threads (one each).
  std::thread writer([&] {
    if (stream->Write(start)) {
      while (auto scan = next_scan()) {
        v1::LocalizeRequest req;
        auto* s = req.mutable_scan();
        s->set_seq(scan->seq);
        s->set_stamp(scan->stamp);
        wire::PoseToProto(scan->T_odom_scan, s->mutable_t_odom_scan());
        *s->mutable_cloud() = wire::MakeCloudHeader(*scan->cloud);
        wire::AppendPointBytes(*scan->cloud, 0, scan->cloud->size(), s->mutable_points());
        if (!stream->Write(req)) break;
      }
    }
    stream->WritesDone();
  });
  v1::LocalizeResponse resp;
  absl::Status bad_answer;
  while (stream->Read(&resp)) {
    LocalizeUpdate u;
    u.seq = resp.seq();
    u.submap_points = resp.submap_points();
    u.scans = resp.scans();
    v1::AlignResponse as_align;
    *as_align.mutable_hypotheses() = resp.hypotheses();
    *as_align.mutable_timings_ms() = resp.timings_ms();
    auto r = wire::ResultFromProto(as_align);
    if (!r.ok()) {
      bad_answer = r.status();
      continue;
    }
    u.hypotheses = std::move(r->hypotheses);
    u.timings_ms = r->timings_ms;
    on_update(u);
  }
  writer.join();
  const grpc::Status s = stream->Finish();
  if (!s.ok()) return wire::FromGrpcStatus(s);
  return bad_answer;
}

absl::StatusOr<bool> RobotClient::IsServing(const std::string& service) {
  grpc::ClientContext ctx;
  SetDeadline(&ctx, std::chrono::milliseconds(5000));
  grpc::health::v1::HealthCheckRequest req;
  req.set_service(service);
  grpc::health::v1::HealthCheckResponse resp;
  const grpc::Status s = health_->Check(&ctx, req, &resp);
  if (!s.ok()) return wire::FromGrpcStatus(s);
  return resp.status() == grpc::health::v1::HealthCheckResponse::SERVING;
}

absl::Status RobotClient::WaitForServing(std::chrono::milliseconds timeout) {
  const auto until = Clock::now() + timeout;
  absl::Status last = absl::DeadlineExceededError("not serving yet");
  while (Clock::now() < until) {
    auto serving = IsServing();
    if (serving.ok() && *serving) return absl::OkStatus();
    if (!serving.ok()) last = serving.status();
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  return absl::DeadlineExceededError(
      "the server did not become SERVING in time (last: " + std::string(last.message()) + ")");
}

}  // namespace mapalign::client
