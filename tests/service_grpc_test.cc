// gRPC conventions of an in-process server on 127.0.0.1: keepalive and connection age reach the
// listeners, refusals carry google.rpc.ErrorInfo / RetryInfo on the wire, and RobotClient retries
// "busy, retry later" refusals (bounded) and uses the channel arguments it is given.
#include <grpcpp/grpcpp.h>
#include <grpcpp/support/client_interceptor.h>
#include <gtest/gtest.h>
#include <spdlog/spdlog.h>

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <mutex>
#include <optional>
#include <string>
#include <thread>

#include "client/robot_client.h"
#include "core/sim/scene.h"
#include "google/rpc/error_details.pb.h"
#include "google/rpc/status.pb.h"
#include "proto/convert.h"
#include "proto/errors.h"
#include "server/server.h"
#include "tests/test_util.h"

namespace mapalign {
namespace {

using std::chrono::milliseconds;
using std::chrono::seconds;

std::chrono::system_clock::time_point In(milliseconds d) {
  return std::chrono::system_clock::now() + d;
}

// An in-process server without maps, with `edit` applied to loopback defaults.
std::unique_ptr<server::Server> StartServer(
    const std::function<void(server::ServerOptions*)>& edit = nullptr,
    server::ServerHooks hooks = {}) {
  server::ServerOptions o;
  o.listen = "127.0.0.1:0";
  o.insecure = true;
  o.busy_retry_delay_s = 0.02;
  if (edit) edit(&o);
  auto s = server::Server::Start(o, std::move(hooks));
  EXPECT_TRUE(s.ok()) << s.status();
  return s.ok() ? std::move(*s) : nullptr;
}

std::string Target(const server::Server& s) { return "127.0.0.1:" + std::to_string(s.port()); }

// Counts the calls of one method started on a channel; `on_start(n)` runs (on the caller's
// thread, before the call goes out) for the n-th.
class CallCounter : public grpc::experimental::ClientInterceptorFactoryInterface {
 public:
  CallCounter(std::string method, std::function<void(int)> on_start)
      : method_(std::move(method)), on_start_(std::move(on_start)) {}
  grpc::experimental::Interceptor* CreateClientInterceptor(
      grpc::experimental::ClientRpcInfo* info) override {
    if (method_ == info->method()) {
      const int n = ++(*count_);
      if (on_start_) on_start_(n);
    }
    return nullptr;  // counting only: no interceptor on the call
  }
  std::shared_ptr<std::atomic<int>> count() const { return count_; }

 private:
  std::string method_;
  std::function<void(int)> on_start_;
  std::shared_ptr<std::atomic<int>> count_ = std::make_shared<std::atomic<int>>(0);
};

// A RobotClient whose channel counts the calls of `method` (CallCounter).
std::unique_ptr<client::RobotClient> CountingClient(const std::string& target,
                                                    client::RobotClientOptions options,
                                                    const std::string& method,
                                                    std::function<void(int)> on_start,
                                                    std::shared_ptr<std::atomic<int>>* count) {
  auto counter = std::make_unique<CallCounter>(method, std::move(on_start));
  *count = counter->count();
  std::vector<std::unique_ptr<grpc::experimental::ClientInterceptorFactoryInterface>> creators;
  creators.push_back(std::move(counter));
  auto channel = grpc::experimental::CreateCustomChannelWithInterceptors(
      target, grpc::InsecureChannelCredentials(), client::MakeChannelArguments(options.channel),
      std::move(creators));
  return std::make_unique<client::RobotClient>(channel, options);
}

// The ErrorInfo and RetryInfo of a status's grpc-status-details-bin, parsed as the wire has them.
struct WireDetails {
  bool parsed = false;
  int code = -1;
  google::rpc::ErrorInfo info;
  bool has_info = false;
  google::rpc::RetryInfo retry;
  bool has_retry = false;
};
WireDetails ParseDetails(const grpc::Status& s) {
  WireDetails d;
  google::rpc::Status st;
  if (!st.ParseFromString(s.error_details())) return d;
  d.parsed = true;
  d.code = st.code();
  for (const auto& any : st.details()) {
    if (any.UnpackTo(&d.info)) {
      d.has_info = any.type_url() == "type.googleapis.com/google.rpc.ErrorInfo";
    }
    if (any.type_url() == "type.googleapis.com/google.rpc.RetryInfo") {
      d.has_retry = any.UnpackTo(&d.retry);
    }
  }
  return d;
}

TEST(GrpcConventionsTest, DefaultsMatchBetweenClientAndServer) {
  const server::ServerOptions o;
  const client::ChannelOptions c;
  // The client's default pings are within the server's enforcement: never a strike.
  EXPECT_GE(c.keepalive_time.count(), o.keepalive_min_ping_interval_s * 1000);
  EXPECT_TRUE(c.keepalive_without_calls);
  std::map<std::string, int> args;
  for (const auto& [k, v] : server::ServerChannelArgs(o)) args[k] = v;
  EXPECT_EQ(args[GRPC_ARG_KEEPALIVE_PERMIT_WITHOUT_CALLS], 1);
  EXPECT_EQ(args[GRPC_ARG_HTTP2_MIN_RECV_PING_INTERVAL_WITHOUT_DATA_MS], 15000);
  EXPECT_EQ(args[GRPC_ARG_HTTP2_MAX_PING_STRIKES], 2);
  EXPECT_EQ(args[GRPC_ARG_KEEPALIVE_TIME_MS], 30000);
  EXPECT_EQ(args[GRPC_ARG_MAX_CONNECTION_AGE_MS], 600000);
  // The grace covers the longest call the server allows (a Localize session).
  EXPECT_GE(args[GRPC_ARG_MAX_CONNECTION_AGE_GRACE_MS], o.max_session_s * 1000);

  // Flags: the grace follows --max-session-seconds unless given; age 0 turns the age off.
  bool help = false;
  const char* argv1[] = {"mapalign-server",    "--insecure", "--max-session-seconds",  "900",
                         "--keepalive-time-s", "20",         "--max-connection-age-s", "120"};
  auto f = server::ParseServerFlags(8, argv1, &help);
  ASSERT_TRUE(f.ok()) << f.status();
  EXPECT_EQ(f->keepalive_time_s, 20.0);
  EXPECT_EQ(f->max_connection_age_s, 120.0);
  EXPECT_EQ(f->max_connection_age_grace_s, 900.0);
  const char* argv2[] = {"mapalign-server",
                         "--insecure",
                         "--max-connection-age-s",
                         "0",
                         "--keep-serving-on-map-failure",
                         "--fusion-owner",
                         "a=10.0.0.7:50051"};
  f = server::ParseServerFlags(7, argv2, &help);
  ASSERT_TRUE(f.ok()) << f.status();
  EXPECT_TRUE(f->keep_serving_on_map_failure);
  EXPECT_EQ(f->fusion_owners.at("a"), "10.0.0.7:50051");
  args.clear();
  for (const auto& [k, v] : server::ServerChannelArgs(*f)) args[k] = v;
  EXPECT_EQ(args.count(GRPC_ARG_MAX_CONNECTION_AGE_MS), 0u);
  const char* argv3[] = {"mapalign-server", "--insecure", "--fusion-owner", "a=nohostport"};
  EXPECT_FALSE(server::ParseServerFlags(4, argv3, &help).ok());
}

TEST(GrpcConventionsTest, ChannelArgumentsReachTheChannel) {
  auto server = StartServer();
  ASSERT_NE(server, nullptr);
  client::ChannelOptions c;
  c.lb_policy = "round_robin";
  auto channel = grpc::CreateCustomChannel(Target(*server), grpc::InsecureChannelCredentials(),
                                           client::MakeChannelArguments(c));
  client::RobotClient rc(channel);
  ASSERT_TRUE(rc.ListMaps().ok());
  // The service config the channel uses: ours, with the policy and the retries of the reads.
  const std::string config = channel->GetServiceConfigJSON();
  EXPECT_NE(config.find("round_robin"), std::string::npos) << config;
  EXPECT_NE(config.find("\"retryPolicy\""), std::string::npos) << config;
  EXPECT_NE(config.find("ListMaps"), std::string::npos) << config;
  EXPECT_EQ(config.find("\"Align\""), std::string::npos) << config;  // not idempotent
  // Create takes the same options.
  client::RobotClientOptions o;
  o.channel = c;
  auto created = client::RobotClient::Create(Target(*server), o);
  ASSERT_TRUE(created.ok()) << created.status();
  EXPECT_TRUE((*created)->ListMaps().ok());
}

TEST(GrpcConventionsTest, MaxConnectionAgeEndsLongStreamsWithUnavailableThenReconnects) {
  auto server = StartServer([](server::ServerOptions* o) {
    o->max_connection_age_s = 0.3;
    o->max_connection_age_grace_s = 0.3;
  });
  ASSERT_NE(server, nullptr);
  auto channel = grpc::CreateCustomChannel(Target(*server), grpc::InsecureChannelCredentials(),
                                           client::MakeChannelArguments({}));
  // A long-lived stream (health Watch) on the connection: after the age and its grace the server
  // closes the connection, and the stream ends with UNAVAILABLE (not at its own deadline).
  auto health = grpc::health::v1::Health::NewStub(channel);
  grpc::ClientContext ctx;
  ctx.set_deadline(In(seconds(60)));
  grpc::health::v1::HealthCheckRequest req;
  auto watch = health->Watch(&ctx, req);
  grpc::health::v1::HealthCheckResponse resp;
  ASSERT_TRUE(watch->Read(&resp));
  EXPECT_EQ(resp.status(), grpc::health::v1::HealthCheckResponse::SERVING);
  while (watch->Read(&resp)) {
  }
  const grpc::Status s = watch->Finish();
  EXPECT_EQ(s.error_code(), grpc::StatusCode::UNAVAILABLE) << s.error_message();
  // The channel reconnects for the next call.
  client::RobotClient rc(channel);
  EXPECT_TRUE(rc.ListMaps().ok());
  // An idle connection is closed at its age too (GOAWAY), and the channel leaves READY.
  ASSERT_EQ(channel->GetState(false), GRPC_CHANNEL_READY);
  EXPECT_TRUE(channel->WaitForStateChange(GRPC_CHANNEL_READY, In(seconds(30))));
  EXPECT_TRUE(rc.ListMaps().ok());
}

TEST(GrpcConventionsTest, PingsFasterThanTheServerAllowsAreRefused) {
  auto server = StartServer([](server::ServerOptions* o) {
    o->keepalive_min_ping_interval_s = 30.0;
    o->keepalive_max_ping_strikes = 1;
    o->max_connection_age_s = 0;  // only the ping policy may close the connection
  });
  ASSERT_NE(server, nullptr);
  client::ChannelOptions c;
  c.keepalive_time = milliseconds(100);  // far below the server's 30 s
  auto channel = grpc::CreateCustomChannel(Target(*server), grpc::InsecureChannelCredentials(),
                                           client::MakeChannelArguments(c));
  client::RobotClient rc(channel);
  ASSERT_TRUE(rc.ListMaps().ok());
  ASSERT_EQ(channel->GetState(false), GRPC_CHANNEL_READY);
  // GOAWAY too_many_pings after the strikes: the idle channel leaves READY.
  EXPECT_TRUE(channel->WaitForStateChange(GRPC_CHANNEL_READY, In(seconds(30))));
}

TEST(GrpcConventionsTest, RefusalsCarryErrorInfoOnTheWire) {
  auto server = StartServer([](server::ServerOptions* o) { o->max_map_file_bytes = 10; });
  ASSERT_NE(server, nullptr);
  auto rc = client::RobotClient::Connect(Target(*server));

  // Unknown map: NOT_FOUND, reason UNKNOWN_MAP with the id, as the serialized google.rpc.Status.
  grpc::ClientContext ctx;
  ctx.set_deadline(In(seconds(30)));
  v1::GetMapInfoRequest req;
  req.set_map_id("nope");
  v1::MapInfo info;
  const grpc::Status s = rc->map_stub().GetMapInfo(&ctx, req, &info);
  ASSERT_EQ(s.error_code(), grpc::StatusCode::NOT_FOUND);
  const WireDetails d = ParseDetails(s);
  ASSERT_TRUE(d.parsed);
  EXPECT_EQ(d.code, static_cast<int>(grpc::StatusCode::NOT_FOUND));
  ASSERT_TRUE(d.has_info);
  EXPECT_EQ(d.info.reason(), "UNKNOWN_MAP");
  EXPECT_EQ(d.info.domain(), "mapalign.v1");
  EXPECT_EQ(d.info.metadata().at("map_id"), "nope");
  EXPECT_FALSE(d.has_retry);

  // RobotClient surfaces them as payloads.
  auto via_client = rc->GetMapInfo("nope");
  EXPECT_EQ(wire::ErrorReason(via_client.status()), "UNKNOWN_MAP");
  EXPECT_EQ(wire::ErrorMetadata(via_client.status()).at("map_id"), "nope");
  EXPECT_EQ(wire::DetailsText(via_client.status()), "reason=UNKNOWN_MAP map_id=nope");

  // A missing server file; a file above --max-map-file-bytes (permanent: no RetryInfo).
  auto missing = rc->LoadMap("m", "/nonexistent/map.pcd");
  EXPECT_EQ(wire::ErrorReason(missing.status()), "MAP_FILE_NOT_FOUND") << missing.status();
  const std::string big = ::testing::TempDir() + "/service_grpc_test_big.pcd";
  {
    std::ofstream f(big);
    f << "more than ten bytes";
  }
  auto too_big = rc->LoadMap("m", big);
  EXPECT_EQ(too_big.status().code(), absl::StatusCode::kResourceExhausted);
  EXPECT_EQ(wire::ErrorReason(too_big.status()), "FILE_TOO_LARGE");
  EXPECT_FALSE(wire::RetryDelay(too_big.status()).has_value());
  std::filesystem::remove(big);

  // An error made without a reason gets its code's name.
  client::TraversabilityCall t;
  t.png_pixels_per_cell = 100;
  auto bad = rc->GetTraversability("nope", t);
  EXPECT_EQ(bad.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(wire::ErrorReason(bad.status()), "INVALID_ARGUMENT");

  // An Align stream is refused at its header, with the same reason.
  grpc::ClientContext actx;
  actx.set_deadline(In(seconds(30)));
  v1::AlignResponse aresp;
  auto w = rc->alignment_stub().Align(&actx, &aresp);
  v1::AlignRequest header;
  header.mutable_header()->set_map_id("nope");
  header.mutable_header()->mutable_cloud()->set_point_count(1);
  w->Write(header);
  w->WritesDone();
  const WireDetails unknown = ParseDetails(w->Finish());
  EXPECT_EQ(unknown.info.reason(), "UNKNOWN_MAP");
}

TEST(GrpcConventionsTest, NotFusionOwnerNamesTheOwner) {
  auto server = StartServer([](server::ServerOptions* o) {
    o->fusion_all_maps = false;
    o->fusion_owners["site"] = "mapalign-0.mapalign-headless:50051";
  });
  ASSERT_NE(server, nullptr);
  auto rc = client::RobotClient::Connect(Target(*server));
  SceneParams p;
  p.extent = 12.0;
  p.objects = 8;
  p.layout_seed = 5;
  auto map = MakeStructuredScene(p);
  ASSERT_TRUE(map.ok());
  ASSERT_TRUE(rc->UploadMap("site", **map).ok());
  auto ready = rc->WaitForMap("site", seconds(240));
  ASSERT_TRUE(ready.ok()) << ready.status();
  ASSERT_EQ(ready->state(), v1::MAP_STATE_READY) << ready->error();
  auto fused = rc->GetOctoMap("site");
  EXPECT_EQ(fused.status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_EQ(wire::ErrorReason(fused.status()), "NOT_FUSION_OWNER");
  EXPECT_EQ(wire::ErrorMetadata(fused.status()).at("owner"), "mapalign-0.mapalign-headless:50051");
  EXPECT_NE(fused.status().message().find("mapalign-0.mapalign-headless:50051"), std::string::npos);
}

// Localize sessions: one slot (--max-sessions 1), held by a raw stream, so a session is refused
// busy (SESSIONS_FULL) at once, with no map needed.
class SessionSlotTest : public ::testing::Test {
 protected:
  void SetUp() override {
    server_ = StartServer([](server::ServerOptions* o) { o->max_sessions = 1; });
    ASSERT_NE(server_, nullptr);
    holder_ = client::RobotClient::Connect(Target(*server_));
    hold_ctx_ = std::make_unique<grpc::ClientContext>();
    hold_ = holder_->alignment_stub().Localize(hold_ctx_.get());
    // The slot is taken when the server starts the call: wait for that, not for a time.
    for (int i = 0; i < 3000 && server_->sessions_in_use() < 1; ++i) {
      std::this_thread::sleep_for(milliseconds(10));
    }
    ASSERT_EQ(server_->sessions_in_use(), 1);
  }
  void TearDown() override { Release(); }
  // Ends the holding stream and waits until the server gave the slot back.
  void Release() {
    if (!hold_) return;
    hold_ctx_->TryCancel();
    (void)hold_->Finish();
    hold_.reset();
    for (int i = 0; i < 3000 && server_->sessions_in_use() > 0; ++i) {
      std::this_thread::sleep_for(milliseconds(10));
    }
  }
  // One session of no scans at an unknown map.
  static absl::Status Session(client::RobotClient& rc) {
    return rc.Localize(
        "nope", [] { return std::optional<client::LocalizeScan>(); },
        [](const client::LocalizeUpdate&) {});
  }

  std::unique_ptr<server::Server> server_;
  std::unique_ptr<client::RobotClient> holder_;
  std::unique_ptr<grpc::ClientContext> hold_ctx_;
  std::unique_ptr<grpc::ClientReaderWriter<v1::LocalizeRequest, v1::LocalizeResponse>> hold_;
};

TEST_F(SessionSlotTest, BusyRefusalCarriesRetryInfoAndTheClientRetriesBounded) {
  // On the wire: RESOURCE_EXHAUSTED, SESSIONS_FULL, RetryInfo of --busy-retry-delay (20 ms).
  grpc::ClientContext ctx;
  ctx.set_deadline(In(seconds(30)));
  auto second = holder_->alignment_stub().Localize(&ctx);
  second->WritesDone();
  const grpc::Status s = second->Finish();
  ASSERT_EQ(s.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED) << s.error_message();
  const WireDetails d = ParseDetails(s);
  EXPECT_EQ(d.info.reason(), "SESSIONS_FULL");
  ASSERT_TRUE(d.has_retry);
  EXPECT_EQ(d.retry.retry_delay().seconds(), 0);
  EXPECT_EQ(d.retry.retry_delay().nanos(), 20'000'000);

  // RobotClient retries it: exactly max_attempts attempts, then the refusal with its details.
  client::RobotClientOptions o;
  o.retry.max_attempts = 3;
  std::shared_ptr<std::atomic<int>> attempts;
  auto rc = CountingClient(Target(*server_), o, "/mapalign.v1.AlignmentService/Localize", nullptr,
                           &attempts);
  const absl::Status r = Session(*rc);
  EXPECT_EQ(r.code(), absl::StatusCode::kResourceExhausted) << r;
  EXPECT_EQ(wire::ErrorReason(r), "SESSIONS_FULL");
  EXPECT_EQ(wire::RetryDelay(r), milliseconds(20));
  EXPECT_EQ(attempts->load(), 3);

  // Bounded by time too: no retry starts after max_total.
  o.retry.max_attempts = 100;
  o.retry.max_total = milliseconds(0);
  auto quick = CountingClient(Target(*server_), o, "/mapalign.v1.AlignmentService/Localize",
                              nullptr, &attempts);
  EXPECT_EQ(Session(*quick).code(), absl::StatusCode::kResourceExhausted);
  EXPECT_EQ(attempts->load(), 1);

  // max_attempts 1: no retry.
  o.retry.max_total = milliseconds(30000);
  o.retry.max_attempts = 1;
  auto once = CountingClient(Target(*server_), o, "/mapalign.v1.AlignmentService/Localize", nullptr,
                             &attempts);
  EXPECT_EQ(Session(*once).code(), absl::StatusCode::kResourceExhausted);
  EXPECT_EQ(attempts->load(), 1);
}

TEST_F(SessionSlotTest, ClientRetryGetsThroughOnceTheSlotIsFree) {
  client::RobotClientOptions o;
  o.retry.max_attempts = 4;
  std::shared_ptr<std::atomic<int>> attempts;
  // The second attempt goes out only once the slot is free again.
  auto rc = CountingClient(
      Target(*server_), o, "/mapalign.v1.AlignmentService/Localize",
      [this](int n) {
        if (n == 2) Release();
      },
      &attempts);
  const absl::Status r = Session(*rc);
  // Past the busy refusal, the session itself is refused: the map does not exist.
  EXPECT_EQ(r.code(), absl::StatusCode::kNotFound) << r;
  EXPECT_EQ(wire::ErrorReason(r), "UNKNOWN_MAP");
  EXPECT_EQ(attempts->load(), 2);
}

}  // namespace
}  // namespace mapalign
