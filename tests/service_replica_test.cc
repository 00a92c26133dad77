// What a replica of a multi-replica deployment needs (docs/deployment.md): --health-listen, a
// second plaintext listener that serves only grpc.health.v1 (Kubernetes' native gRPC probes cannot
// speak TLS) following the main server's status, and --fusion-maps, one fused-map writer per map.
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>
#include <spdlog/spdlog.h>

#include <chrono>
#include <filesystem>
#include <future>
#include <string>
#include <thread>

#include "client/robot_client.h"
#include "core/cloud/io.h"
#include "core/sim/scene.h"
#include "grpc/health/v1/health.grpc.pb.h"
#include "mapalign/v1/mapalign.grpc.pb.h"
#include "server/server.h"

namespace mapalign {
namespace {

// The health status of the server at `port` (empty service name), or the RPC's error code.
grpc::StatusCode Check(int port, grpc::health::v1::HealthCheckResponse::ServingStatus* status) {
  auto channel =
      grpc::CreateChannel("127.0.0.1:" + std::to_string(port), grpc::InsecureChannelCredentials());
  auto stub = grpc::health::v1::Health::NewStub(channel);
  grpc::ClientContext ctx;
  ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(5));
  grpc::health::v1::HealthCheckRequest req;
  grpc::health::v1::HealthCheckResponse resp;
  const grpc::Status s = stub->Check(&ctx, req, &resp);
  *status = resp.status();
  return s.error_code();
}

TEST(HealthListenTest, ServesOnlyHealthAndFollowsTheMainServer) {
  spdlog::set_level(spdlog::level::warn);
  const std::string dir =
      ::testing::TempDir() + "/mapalign_health_listen_" + std::to_string(::getpid());
  std::filesystem::create_directories(dir);
  SceneParams sp;
  sp.extent = 20.0;
  sp.objects = 10;
  sp.spacing = 0.2;
  auto map = MakeStructuredScene(sp);
  ASSERT_TRUE(map.ok());
  ASSERT_TRUE(SavePcd(dir + "/map.pcd", **map).ok());

  server::ServerOptions o;
  o.listen = "127.0.0.1:0";
  o.health_listen = "127.0.0.1:0";
  o.insecure = true;
  o.workers = 1;
  o.maps.push_back({"site", dir + "/map.pcd"});
  std::promise<void> release;
  std::shared_future<void> released = release.get_future().share();
  server::ServerHooks hooks;
  hooks.before_build = [released](const std::string&) { released.wait(); };
  auto s = server::Server::Start(o, hooks);
  ASSERT_TRUE(s.ok()) << s.status();
  const int health_port = (*s)->health_port();
  ASSERT_GT(health_port, 0);
  EXPECT_NE(health_port, (*s)->port());

  // While the start-up map builds: NOT_SERVING on both ports.
  grpc::health::v1::HealthCheckResponse::ServingStatus status{};
  ASSERT_EQ(Check(health_port, &status), grpc::StatusCode::OK);
  EXPECT_EQ(status, grpc::health::v1::HealthCheckResponse::NOT_SERVING);
  ASSERT_EQ(Check((*s)->port(), &status), grpc::StatusCode::OK);
  EXPECT_EQ(status, grpc::health::v1::HealthCheckResponse::NOT_SERVING);

  // Once READY: SERVING on the health port too.
  release.set_value();
  auto settled = (*s)->maps().WaitSettled("site");
  ASSERT_TRUE(settled.ok());
  ASSERT_EQ(settled->state, server::MapState::kReady) << settled->error;
  bool serving = false;
  for (int i = 0; i < 100 && !serving; ++i) {
    serving = Check(health_port, &status) == grpc::StatusCode::OK &&
              status == grpc::health::v1::HealthCheckResponse::SERVING;
    if (!serving) std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  EXPECT_TRUE(serving);

  // Nothing but health there: the map service is not served on the health port.
  auto channel = grpc::CreateChannel("127.0.0.1:" + std::to_string(health_port),
                                     grpc::InsecureChannelCredentials());
  auto maps = v1::MapService::NewStub(channel);
  grpc::ClientContext ctx;
  ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(5));
  v1::ListMapsRequest req;
  v1::ListMapsResponse resp;
  EXPECT_EQ(maps->ListMaps(&ctx, req, &resp).error_code(), grpc::StatusCode::UNIMPLEMENTED);

  // After shutdown the health port is closed.
  (*s)->Shutdown(std::chrono::milliseconds(100));
  EXPECT_NE(Check(health_port, &status), grpc::StatusCode::OK);
  std::filesystem::remove_all(dir);
}

// A replica that does not own a map's fused map still aligns against it, but refuses Localize
// (which feeds the fused map) and fused-map reads with FAILED_PRECONDITION naming the flag.
TEST(FusionOwnerTest, ANonOwnerAlignsButRefusesLocalizeAndFusedMapReads) {
  spdlog::set_level(spdlog::level::warn);
  SceneParams sp;
  sp.extent = 30.0;
  sp.objects = 30;
  sp.spacing = 0.15;
  auto map = MakeStructuredScene(sp);
  ASSERT_TRUE(map.ok());
  server::ServerOptions o;
  o.listen = "127.0.0.1:0";
  o.insecure = true;
  o.workers = 1;
  o.fusion_all_maps = false;  // --fusion-maps none
  auto s = server::Server::Start(o);
  ASSERT_TRUE(s.ok()) << s.status();
  auto client = client::RobotClient::Connect("127.0.0.1:" + std::to_string((*s)->port()));
  ASSERT_TRUE(client->UploadMap("site", **map).ok());
  auto settled = (*s)->maps().WaitSettled("site");
  ASSERT_TRUE(settled.ok());
  ASSERT_EQ(settled->state, server::MapState::kReady) << settled->error;

  sp.crop_centre = Eigen::Vector2d(1.0, 2.0);
  sp.crop_radius = 10.0;
  sp.noise_seed = 9;
  auto sub = MakeStructuredScene(sp);
  ASSERT_TRUE(sub.ok());
  EXPECT_TRUE(client->Align("site", **sub).ok());

  const auto octo = client->GetOctoMap("site");
  EXPECT_EQ(octo.status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_NE(octo.status().message().find("--fusion-maps"), std::string::npos) << octo.status();

  bool sent = false;
  const absl::Status loc = client->Localize(
      "site",
      [&]() -> std::optional<client::LocalizeScan> {
        if (sent) return std::nullopt;
        sent = true;
        client::LocalizeScan scan;
        scan.points = ToPoints(**sub);
        return scan;
      },
      [](const client::LocalizeUpdate&) {});
  EXPECT_EQ(loc.code(), absl::StatusCode::kFailedPrecondition) << loc;
}

}  // namespace
}  // namespace mapalign
