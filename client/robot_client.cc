#include "client/robot_client.h"

#include <grpc/grpc.h>
#include <grpcpp/create_channel.h>
#include <grpcpp/security/credentials.h>

#include <algorithm>
#include <atomic>
#include <cstdio>
#include <fstream>
#include <random>
#include <thread>

#include "absl/strings/ascii.h"
#include "absl/strings/str_cat.h"
#include "core/util/file.h"
#include "net/tls.h"
#include "proto/fusion_convert.h"
#include "proto/wire.h"

namespace mapalign::client {
namespace {

// The request's AlignParams from the call's options.
void FillParams(const AlignCall& call, v1::AlignParams* p) {
  p->set_preset(call.preset);
  p->set_voxel_size(call.voxel_size);
  p->set_max_hypotheses(call.max_hypotheses);
  if (call.min_confidence) p->set_min_confidence(*call.min_confidence);
  if (call.seed) p->set_seed(*call.seed);
  if (!call.estimator.empty()) {
    // The wire enum for a known name; any other name goes as it is, for the server to refuse
    // with the accepted ones.
    v1::Estimator e = v1::ESTIMATOR_UNSPECIFIED;
    if (v1::Estimator_Parse("ESTIMATOR_" + absl::AsciiStrToUpper(call.estimator), &e) &&
        e != v1::ESTIMATOR_UNSPECIFIED) {
      p->set_estimator_kind(e);
    } else {
      p->set_estimator(call.estimator);
    }
  }
  if (!call.grid_mode.empty()) {
    if (auto grid = GridModeByName(call.grid_mode)) p->set_grid_mode(*grid);
  }
  wire::AlignRequestToProto(AlignRequestOf(call), p);
}

using Clock = std::chrono::steady_clock;

std::size_t ChunkPoints(const RobotClientOptions& o) {
  return o.chunk_points > 0 ? o.chunk_points : wire::kDefaultChunkPoints;
}

// Scans a Localize session keeps for sending again when it is refused busy before any update.
constexpr std::size_t kMaxReplayScans = 64;

int Ms(std::chrono::milliseconds d) {
  return static_cast<int>(std::min<long long>(d.count(), INT32_MAX));
}

}  // namespace

AlignRequest AlignRequestOf(const AlignCall& call) {
  AlignRequest r;
  r.submap_gravity = call.gravity;
  r.prior = call.prior;
  return r;
}

std::optional<v1::GridMode> GridModeByName(const std::string& name) {
  v1::GridMode mode = v1::GRID_MODE_UNSPECIFIED;
  if (!v1::GridMode_Parse("GRID_MODE_" + absl::AsciiStrToUpper(name), &mode) ||
      mode == v1::GRID_MODE_UNSPECIFIED) {
    return std::nullopt;
  }
  return mode;
}

absl::Status ValidateCall(const AlignCall& call) {
  absl::Status s = ValidateAlignRequest(AlignRequestOf(call));
  if (s.ok() && !call.grid_mode.empty() && !GridModeByName(call.grid_mode)) {
    s = absl::InvalidArgumentError(
        absl::StrCat("grid: expected auto, only or off, got '", call.grid_mode, "'"));
  }
  return s.ok() ? s : wire::WithReason(s, wire::reason::kBadParams);
}

std::string ServiceConfigJson(const ChannelOptions& options) {
  std::string json = "{";
  if (!options.lb_policy.empty()) {
    absl::StrAppend(&json, R"("loadBalancingConfig":[{")", options.lb_policy, R"(":{}}])");
  }
  if (options.retry_unavailable) {
    // Only calls that change nothing on the server: a retried LoadMap, UploadMap, Align or
    // Localize could run twice (or answer ALREADY_EXISTS for its own first attempt).
    absl::StrAppend(&json, options.lb_policy.empty() ? "" : ",", R"("methodConfig":[{"name":[)",
                    R"({"service":"mapalign.v1.MapService","method":"ListMaps"},)",
                    R"({"service":"mapalign.v1.MapService","method":"GetMapInfo"},)",
                    R"({"service":"mapalign.v1.FusionService","method":"GetOctoMap"},)",
                    R"({"service":"mapalign.v1.FusionService","method":"GetTraversability"},)",
                    R"({"service":"grpc.health.v1.Health","method":"Check"}],)",
                    R"("retryPolicy":{"maxAttempts":4,"initialBackoff":"0.2s",)",
                    R"("maxBackoff":"2s","backoffMultiplier":2,)",
                    R"("retryableStatusCodes":["UNAVAILABLE"]}}])");
  }
  json += "}";
  return json;
}

grpc::ChannelArguments MakeChannelArguments(const ChannelOptions& options) {
  grpc::ChannelArguments args;
  if (options.keepalive_time.count() > 0) {
    args.SetInt(GRPC_ARG_KEEPALIVE_TIME_MS, Ms(options.keepalive_time));
    args.SetInt(GRPC_ARG_KEEPALIVE_TIMEOUT_MS, Ms(options.keepalive_timeout));
    args.SetInt(GRPC_ARG_KEEPALIVE_PERMIT_WITHOUT_CALLS, options.keepalive_without_calls ? 1 : 0);
    // Keep pinging an idle connection (gRPC stops after 2 pings without data, and spaces pings
    // without data 5 min apart, unless told otherwise).
    args.SetInt(GRPC_ARG_HTTP2_MAX_PINGS_WITHOUT_DATA, 0);
    args.SetInt(GRPC_ARG_HTTP2_MIN_SENT_PING_INTERVAL_WITHOUT_DATA_MS, Ms(options.keepalive_time));
  }
  if (options.max_receive_message_bytes > 0) {
    args.SetMaxReceiveMessageSize(options.max_receive_message_bytes);
  }
  if (options.max_send_message_bytes > 0)
    args.SetMaxSendMessageSize(options.max_send_message_bytes);
  if (!options.lb_policy.empty()) args.SetLoadBalancingPolicyName(options.lb_policy);
  args.SetServiceConfigJSON(ServiceConfigJson(options));
  return args;
}

RobotClient::RobotClient(std::shared_ptr<grpc::Channel> channel, RobotClientOptions options)
    : options_(options),
      channel_(std::move(channel)),
      maps_(v1::MapService::NewStub(channel_)),
      alignment_(v1::AlignmentService::NewStub(channel_)),
      health_(grpc::health::v1::Health::NewStub(channel_)),
      fusion_(v1::FusionService::NewStub(channel_)) {}

std::unique_ptr<RobotClient> RobotClient::Connect(const std::string& target,
                                                  RobotClientOptions options) {
  return std::make_unique<RobotClient>(
      grpc::CreateCustomChannel(target, grpc::InsecureChannelCredentials(),
                                MakeChannelArguments(options.channel)),
      options);
}

absl::StatusOr<std::unique_ptr<RobotClient>> RobotClient::Create(const std::string& target,
                                                                 RobotClientOptions options) {
  if (!options.tls && options.ca.empty() && options.cert.empty() && options.key.empty()) {
    return Connect(target, std::move(options));
  }
  auto creds =
      tls::MakeChannelCredentials(tls::ClientTlsFiles{options.ca, options.cert, options.key});
  if (!creds.ok()) return creds.status();
  return std::make_unique<RobotClient>(
      grpc::CreateCustomChannel(target, *creds, MakeChannelArguments(options.channel)),
      std::move(options));
}

void RobotClient::AddCredentials(grpc::ClientContext* ctx) const {
  if (!options_.token.empty()) ctx->AddMetadata("authorization", "Bearer " + options_.token);
}

void RobotClient::SetDeadline(grpc::ClientContext* ctx, std::chrono::milliseconds timeout,
                              std::chrono::milliseconds recommended) const {
  const std::chrono::milliseconds t = timeout.count() > 0            ? timeout
                                      : options_.timeout.count() > 0 ? options_.timeout
                                                                     : recommended;
  if (t.count() > 0) ctx->set_deadline(std::chrono::system_clock::now() + t);
  AddCredentials(ctx);
}

absl::Status RobotClient::RetryBusy(const std::function<absl::Status()>& attempt,
                                    const std::function<bool()>& may_retry) const {
  thread_local std::minstd_rand jitter_rng{std::random_device{}()};
  const auto start = Clock::now();
  for (int n = 1;; ++n) {
    absl::Status s = attempt();
    if (s.code() != absl::StatusCode::kResourceExhausted) return s;
    const auto delay = wire::RetryDelay(s);
    if (!delay || n >= options_.retry.max_attempts || (may_retry && !may_retry())) return s;
    // At least the server's delay, plus up to 20% so that refused robots do not return together.
    auto wait = std::min(*delay, options_.retry.max_delay);
    wait += std::chrono::milliseconds(std::uniform_int_distribution<long long>(
        0, std::max<long long>(0, wait.count() / 5))(jitter_rng));
    if (Clock::now() + wait - start > options_.retry.max_total) return s;
    std::this_thread::sleep_for(wait);
  }
}

absl::StatusOr<std::vector<v1::MapInfo>> RobotClient::ListMaps() {
  v1::ListMapsResponse resp;
  const absl::Status s = RetryBusy([&] {
    grpc::ClientContext ctx;
    SetDeadline(&ctx, {}, recommended_deadline::kListMaps);
    resp.Clear();
    return wire::FromGrpcStatus(maps_->ListMaps(&ctx, v1::ListMapsRequest(), &resp));
  });
  if (!s.ok()) return s;
  return std::vector<v1::MapInfo>(resp.maps().begin(), resp.maps().end());
}

absl::StatusOr<v1::MapInfo> RobotClient::GetMapInfo(const std::string& map_id) {
  v1::GetMapInfoRequest req;
  req.set_map_id(map_id);
  v1::MapInfo info;
  const absl::Status s = RetryBusy([&] {
    grpc::ClientContext ctx;
    SetDeadline(&ctx, {}, recommended_deadline::kGetMapInfo);
    info.Clear();
    return wire::FromGrpcStatus(maps_->GetMapInfo(&ctx, req, &info));
  });
  if (!s.ok()) return s;
  return info;
}

absl::StatusOr<v1::MapInfo> RobotClient::LoadMap(const std::string& map_id,
                                                 const std::string& server_path) {
  v1::LoadMapRequest req;
  req.set_map_id(map_id);
  req.set_path(server_path);
  v1::MapInfo info;
  const absl::Status s = RetryBusy([&] {
    grpc::ClientContext ctx;
    SetDeadline(&ctx, {}, recommended_deadline::kLoadMap);
    info.Clear();
    return wire::FromGrpcStatus(maps_->LoadMap(&ctx, req, &info));
  });
  if (!s.ok()) return s;
  return info;
}

absl::StatusOr<v1::MapInfo> RobotClient::UploadMap(
    const std::string& map_id, PointsView map,
    const std::function<void(std::size_t sent_points)>& on_progress) {
  v1::MapInfo info;
  const absl::Status s = RetryBusy([&] {
    grpc::ClientContext ctx;
    SetDeadline(&ctx, {}, recommended_deadline::kUploadMap);
    info.Clear();
    auto writer = maps_->UploadMap(&ctx, &info);
    v1::UploadMapRequest req;
    req.mutable_header()->set_map_id(map_id);
    *req.mutable_header()->mutable_cloud() = wire::MakeCloudHeader(map);
    if (writer->Write(req)) {
      std::size_t sent = 0;
      wire::ForEachChunk(map, ChunkPoints(options_), [&](std::string&& bytes) {
        sent += bytes.size() / wire::kBytesPerPoint;
        v1::UploadMapRequest chunk;
        chunk.mutable_chunk()->set_points(std::move(bytes));
        const bool ok = writer->Write(chunk);
        if (on_progress) on_progress(sent);
        return ok;
      });
    }
    writer->WritesDone();
    return wire::FromGrpcStatus(writer->Finish());
  });
  if (!s.ok()) return s;
  return info;
}

absl::StatusOr<v1::MapInfo> RobotClient::WaitForMap(
    const std::string& map_id, std::chrono::milliseconds timeout,
    const std::function<void(const v1::MapInfo&)>& on_poll) {
  const auto until = Clock::now() + timeout;
  for (;;) {
    auto info = GetMapInfo(map_id);
    if (!info.ok() || info->state() != v1::MAP_STATE_LOADING) return info;
    if (on_poll) on_poll(*info);
    if (Clock::now() > until) {
      return absl::DeadlineExceededError("map '" + map_id + "' is still loading");
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
}

absl::StatusOr<AlignReply> RobotClient::Align(const std::string& map_id, PointsView submap,
                                              const AlignCall& call) {
  if (absl::Status s = ValidateCall(call); !s.ok()) return s;
  absl::StatusOr<AlignReply> reply = absl::UnknownError("not run");
  (void)RetryBusy([&] {  // the last attempt's status is in `reply`
    reply = AlignOnce(map_id, submap, call);
    return reply.status();
  });
  return reply;
}

absl::StatusOr<AlignReply> RobotClient::AlignOnce(const std::string& map_id, PointsView submap,
                                                  const AlignCall& call) {
  const auto t0 = Clock::now();
  grpc::ClientContext ctx;
  SetDeadline(&ctx, call.timeout, recommended_deadline::kAlign);
  v1::AlignResponse resp;
  auto writer = alignment_->Align(&ctx, &resp);
  v1::AlignRequest req;
  auto* h = req.mutable_header();
  h->set_map_id(map_id);
  h->set_request_id(call.request_id);
  FillParams(call, h->mutable_params());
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
  auto hypotheses = wire::HypothesesFromProto(resp.hypotheses());
  if (!hypotheses.ok()) return hypotheses.status();
  AlignReply reply;
  reply.hypotheses = std::move(*hypotheses);
  reply.timings_ms = wire::TimingsFromProto(resp.timings_ms());
  reply.diagnostics = resp.diagnostics();
  reply.preset = resp.preset();
  reply.map_id = resp.map_id();
  reply.request_id = resp.request_id();
  reply.queue_ms = resp.queue_ms();
  reply.receive_ms = resp.receive_ms();
  reply.round_trip_ms = std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
  return reply;
}

absl::Status RobotClient::Localize(const std::string& map_id,
                                   const std::function<std::optional<LocalizeScan>()>& next_scan,
                                   const std::function<void(const LocalizeUpdate&)>& on_update,
                                   const LocalizeCall& call) {
  if (absl::Status s = ValidateCall(call.align); !s.ok()) return s;
  // The scans of attempts that got no update yet, to send again when the session is retried.
  // Touched by the writer thread of one attempt at a time, and between attempts.
  std::vector<LocalizeScan> replay;
  std::size_t replayed = 0;
  bool replayable = true, ended = false;
  std::atomic<bool> updated{false};
  auto scans = [&]() -> std::optional<LocalizeScan> {
    if (replayed < replay.size()) return replay[replayed++];
    if (ended) return std::nullopt;
    std::optional<LocalizeScan> scan = next_scan();
    if (!scan) {
      ended = true;
    } else if (replayable) {
      if (updated || replay.size() >= kMaxReplayScans) {
        replayable = false;
        replay.clear();
      } else {
        replay.push_back(*scan);
      }
      replayed = replay.size();
    }
    return scan;
  };
  auto updates = [&](const LocalizeUpdate& u) {
    updated = true;
    on_update(u);
  };
  return RetryBusy(
      [&] {
        replayed = 0;
        return LocalizeOnce(map_id, scans, updates, call);
      },
      [&] { return replayable && !updated; });
}

absl::Status RobotClient::LocalizeOnce(
    const std::string& map_id, const std::function<std::optional<LocalizeScan>()>& next_scan,
    const std::function<void(const LocalizeUpdate&)>& on_update, const LocalizeCall& call) {
  grpc::ClientContext ctx;
  // A session has no deadline unless the call gives one (options.timeout is for single calls;
  // recommended_deadline::kLocalize is none).
  if (call.align.timeout.count() > 0) {
    SetDeadline(&ctx, call.align.timeout, recommended_deadline::kLocalize);
  } else {
    AddCredentials(&ctx);
  }
  auto stream = alignment_->Localize(&ctx);
  v1::LocalizeRequest start;
  auto* st = start.mutable_start();
  st->set_map_id(map_id);
  st->set_session_id(call.session_id);
  st->set_max_submap_points(call.max_submap_points);
  FillParams(call.align, st->mutable_params());
  // Reads and writes of one stream may run on two threads (one each).
  std::thread writer([&] {
    if (stream->Write(start)) {
      while (auto scan = next_scan()) {
        v1::LocalizeRequest req;
        auto* s = req.mutable_scan();
        s->set_seq(scan->seq);
        s->set_stamp(scan->stamp);
        wire::PoseToProto(scan->T_odom_scan, s->mutable_t_odom_scan());
        *s->mutable_cloud() = wire::MakeCloudHeader(scan->points);
        wire::AppendPointBytes(scan->points, 0, scan->points.size(), s->mutable_points());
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
    auto hypotheses = wire::HypothesesFromProto(resp.hypotheses());
    if (!hypotheses.ok()) {
      bad_answer = hypotheses.status();
      continue;
    }
    u.hypotheses = std::move(*hypotheses);
    u.timings_ms = wire::TimingsFromProto(resp.timings_ms());
    on_update(u);
  }
  writer.join();
  const grpc::Status s = stream->Finish();
  if (!s.ok()) return wire::FromGrpcStatus(s);
  return bad_answer;
}

absl::StatusOr<bool> RobotClient::IsServing(const std::string& service) {
  grpc::ClientContext ctx;
  SetDeadline(&ctx, recommended_deadline::kHealthCheck, recommended_deadline::kHealthCheck);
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

absl::StatusOr<OctoMapReply> RobotClient::GetOctoMap(const std::string& map_id,
                                                     const OctoMapCall& call) {
  absl::StatusOr<OctoMapReply> reply = absl::UnknownError("not run");
  (void)RetryBusy([&] {  // the last attempt's status is in `reply`
    reply = GetOctoMapOnce(map_id, call);
    return reply.status();
  });
  return reply;
}

absl::StatusOr<OctoMapReply> RobotClient::GetOctoMapOnce(const std::string& map_id,
                                                         const OctoMapCall& call) {
  const auto t0 = Clock::now();
  grpc::ClientContext ctx;
  SetDeadline(&ctx, call.timeout, recommended_deadline::kGetOctoMap);
  v1::GetOctoMapRequest req;
  req.set_map_id(map_id);
  if (call.bbox) wire::BoxToProto(*call.bbox, req.mutable_bbox());
  if (call.known_version) req.set_known_version(*call.known_version);
  req.set_known_uid(call.known_uid);
  req.set_chunk_bytes(call.chunk_bytes);
  auto reader = fusion_->GetOctoMap(&ctx, req);
  OctoMapReply reply;
  v1::GetOctoMapResponse msg;
  bool have_header = false;
  absl::Status bad;
  while (reader->Read(&msg)) {
    if (msg.has_header()) {
      if (have_header && bad.ok()) bad = absl::DataLossError("a second header in the stream");
      reply.header = msg.header();
      have_header = true;
      if (reply.header.total_bytes() < (1ull << 32)) reply.bt.reserve(reply.header.total_bytes());
    } else if (msg.has_chunk()) {
      if (!have_header && bad.ok()) bad = absl::DataLossError("a chunk before the header");
      reply.bt += msg.chunk();
      ++reply.chunks;
    }
  }
  const grpc::Status s = reader->Finish();
  if (!s.ok()) return wire::FromGrpcStatus(s);
  if (!bad.ok()) return bad;
  if (!have_header) return absl::DataLossError("the server sent no header");
  if (!reply.header.up_to_date()) {
    if (reply.bt.size() != reply.header.total_bytes() ||
        wire::Fnv1a64(reply.bt) != reply.header.checksum_fnv1a64()) {
      return absl::DataLossError("the received .bt does not match its header (size or checksum)");
    }
  }
  reply.round_trip_ms = std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
  return reply;
}

absl::StatusOr<OctoMapReply> RobotClient::GetOctoMapToFile(const std::string& map_id,
                                                           const std::string& path,
                                                           const OctoMapCall& call) {
  auto reply = GetOctoMap(map_id, call);
  if (!reply.ok() || reply->header.up_to_date()) return reply;
  if (absl::Status s = WriteFileAtomically(path, reply->bt); !s.ok()) return s;
  return reply;
}

absl::Status RobotClient::WatchOctoMap(
    const std::string& map_id, const std::function<bool(const v1::OctoMapUpdate&)>& on_update,
    std::uint64_t max_updates, std::chrono::milliseconds timeout) {
  bool updated = false;  // a watch that delivered updates is not retried
  return RetryBusy(
      [&] {
        grpc::ClientContext ctx;
        // No deadline unless given (options.timeout is for single calls;
        // recommended_deadline::kWatchOctoMap is none).
        if (timeout.count() > 0) {
          SetDeadline(&ctx, timeout, recommended_deadline::kWatchOctoMap);
        } else {
          AddCredentials(&ctx);
        }
        v1::WatchOctoMapRequest req;
        req.set_map_id(map_id);
        req.set_max_updates(max_updates);
        auto reader = fusion_->WatchOctoMap(&ctx, req);
        v1::OctoMapUpdate u;
        bool stopped = false;
        while (reader->Read(&u)) {
          updated = true;
          if (!stopped && !on_update(u)) {
            stopped = true;
            ctx.TryCancel();  // drain what is in flight, then Finish reports CANCELLED
          }
        }
        const grpc::Status s = reader->Finish();
        if (stopped && s.error_code() == grpc::StatusCode::CANCELLED) return absl::OkStatus();
        return wire::FromGrpcStatus(s);
      },
      [&] { return !updated; });
}

absl::StatusOr<TraversabilityReply> RobotClient::GetTraversability(const std::string& map_id,
                                                                   const TraversabilityCall& call) {
  absl::StatusOr<TraversabilityReply> reply = absl::UnknownError("not run");
  (void)RetryBusy([&] {  // the last attempt's status is in `reply`
    reply = GetTraversabilityOnce(map_id, call);
    return reply.status();
  });
  return reply;
}

absl::StatusOr<TraversabilityReply> RobotClient::GetTraversabilityOnce(
    const std::string& map_id, const TraversabilityCall& call) {
  grpc::ClientContext ctx;
  SetDeadline(&ctx, call.timeout, recommended_deadline::kGetTraversability);
  v1::GetTraversabilityRequest req;
  req.set_map_id(map_id);
  if (call.bbox) wire::BoxToProto(*call.bbox, req.mutable_bbox());
  wire::TraversabilityParamsToProto(call.params, req.mutable_params());
  req.set_want_png(call.want_png);
  req.set_png_pixels_per_cell(static_cast<std::uint32_t>(std::max(0, call.png_pixels_per_cell)));
  req.set_want_source_png(call.want_source_png);
  v1::GetTraversabilityResponse resp;
  const grpc::Status s = fusion_->GetTraversability(&ctx, req, &resp);
  if (!s.ok()) return wire::FromGrpcStatus(s);
  auto grid = wire::GridFromProto(resp);
  if (!grid.ok()) return grid.status();
  TraversabilityReply reply;
  reply.grid = std::move(*grid);
  reply.png = std::move(*resp.mutable_png());
  reply.source_png = std::move(*resp.mutable_source_png());
  reply.uid = resp.uid();
  return reply;
}

}  // namespace mapalign::client
