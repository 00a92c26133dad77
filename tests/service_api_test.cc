// Every RPC of an in-process mapalign server on 127.0.0.1, with good and bad input.
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>
#include <spdlog/spdlog.h>

#include <chrono>
#include <condition_variable>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <mutex>
#include <optional>
#include <regex>
#include <set>
#include <thread>

#include "client/robot_client.h"
#include "core/cloud/io.h"
#include "core/eval/metrics.h"
#include "core/pipeline/presets.h"
#include "core/sim/scene.h"
#include "core/util/version.h"
#include "proto/convert.h"
#include "server/alignment_service.h"
#include "server/server.h"
#include "tests/metrics_scrape.h"
#include "tests/test_paths.h"
#include "tests/test_util.h"

namespace mapalign {
namespace {

using std::chrono::milliseconds;

// Holds threads at a hook until opened; counts who is waiting (no timers involved).
class Gate {
 public:
  void Pass() {
    std::unique_lock<std::mutex> lock(mu_);
    ++waiting_;
    cv_.notify_all();
    cv_.wait(lock, [&] { return open_; });
    --waiting_;
  }
  void Close() {
    std::lock_guard<std::mutex> lock(mu_);
    open_ = false;
  }
  void Open() {
    {
      std::lock_guard<std::mutex> lock(mu_);
      open_ = true;
    }
    cv_.notify_all();
  }
  void WaitForWaiters(int n) {
    std::unique_lock<std::mutex> lock(mu_);
    cv_.wait(lock, [&] { return waiting_ >= n; });
  }

 private:
  std::mutex mu_;
  std::condition_variable cv_;
  bool open_ = true;
  int waiting_ = 0;
};

// Under the sanitizers a 20 m site with 20 objects and an 8 m sub-map (tests/test_util.h).
SceneParams Site() {
  const bool small = testing::SmallInputs();
  SceneParams p;
  p.extent = small ? 20.0 : 30.0;
  p.objects = small ? 20 : 40;
  p.spacing = 0.12;
  p.layout_seed = 21;
  p.noise_seed = 3;
  return p;
}

class ServiceTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    spdlog::set_level(spdlog::level::warn);
    dir_ = new std::string(::testing::TempDir() + "/mapalign_service_test_" +
                           std::to_string(::getpid()));
    std::filesystem::create_directories(*dir_);
    auto map = MakeStructuredScene(Site());
    ASSERT_TRUE(map.ok());
    map_ = new CloudPtr(*map);
    SceneParams sp = Site();
    sp.noise_seed = 8;
    sp.spacing = 0.15;
    sp.crop_centre = Eigen::Vector2d(2.0, -1.0);
    sp.crop_radius = testing::SmallInputs() ? 8.0 : 11.0;
    auto sub = MakeStructuredScene(sp);
    ASSERT_TRUE(sub.ok());
    truth_ = new Eigen::Isometry3d(RandomTransform(17, 8.0).inverse());  // T_map_submap
    submap_ = new CloudPtr(TransformCloud(**sub, truth_->inverse()));
    ASSERT_TRUE(SavePcd(*dir_ + "/map.pcd", **map_).ok());

    server::ServerOptions o;
    o.listen = "127.0.0.1:0";
    o.workers = 1;
    o.max_queue = 0;
    o.max_points = 200000;
    o.max_message_bytes = 1024 * 1024;
    o.cache_dir = *dir_ + "/cache";
    o.metrics = "127.0.0.1:0";  // scraped over HTTP by the metrics tests
    server::ServerHooks hooks;
    hooks.before_align = [](const std::string&) { align_gate_.Pass(); };
    hooks.before_build = [](const std::string&) { build_gate_.Pass(); };
    auto s = server::Server::Start(o, hooks);
    ASSERT_TRUE(s.ok()) << s.status();
    server_ = s->release();
    // No retries of busy refusals: the tests below see each refusal as it comes
    // (tests/service_grpc_test.cc tests the retries).
    client::RobotClientOptions no_retry;
    no_retry.retry.max_attempts = 1;
    client_ = client::RobotClient::Connect("127.0.0.1:" + std::to_string(server_->port()), no_retry)
                  .release();
    auto up = client_->UploadMap("site", **map_);
    ASSERT_TRUE(up.ok()) << up.status();
    EXPECT_EQ(up->state(), v1::MAP_STATE_LOADING);
    auto settled = server_->maps().WaitSettled("site");
    ASSERT_TRUE(settled.ok());
    ASSERT_EQ(settled->state, server::MapState::kReady) << settled->error;
  }
  static void TearDownTestSuite() {
    align_gate_.Open();
    build_gate_.Open();
    delete client_;
    delete server_;
    std::filesystem::remove_all(*dir_);
    delete dir_;
    delete map_;
    delete submap_;
    delete truth_;
  }

  // Sends `messages` on a raw Align stream and returns the status.
  static grpc::Status RawAlign(const std::vector<v1::AlignRequest>& messages,
                               v1::AlignResponse* response = nullptr) {
    grpc::ClientContext ctx;
    ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(60));
    v1::AlignResponse local;
    auto w = client_->alignment_stub().Align(&ctx, response ? response : &local);
    for (const auto& m : messages) {
      if (!w->Write(m)) break;
    }
    w->WritesDone();
    return w->Finish();
  }
  static v1::AlignRequest Header(const std::string& map_id, const v1::CloudHeader& cloud) {
    v1::AlignRequest r;
    r.mutable_header()->set_map_id(map_id);
    *r.mutable_header()->mutable_cloud() = cloud;
    return r;
  }
  static v1::AlignRequest Chunk(const Cloud& c, std::size_t begin, std::size_t end) {
    v1::AlignRequest r;
    wire::AppendPointBytes(c, begin, end, r.mutable_chunk()->mutable_points());
    return r;
  }
  // Header + the whole cloud in ~64 KiB chunks.
  static std::vector<v1::AlignRequest> Stream(const std::string& map_id, const Cloud& c) {
    std::vector<v1::AlignRequest> m = {Header(map_id, wire::MakeCloudHeader(c))};
    for (std::size_t i = 0; i < c.size(); i += wire::kDefaultChunkPoints) {
      m.push_back(Chunk(c, i, i + wire::kDefaultChunkPoints));
    }
    return m;
  }
  // A scrape of `port`'s /metrics (an empty one, with a failure recorded, when it fails).
  static scrape::Scrape ScrapeMetrics(int port = 0) {
    auto s = scrape::Scrape::Get(port > 0 ? port : server_->metrics_port());
    if (!s.ok()) {
      ADD_FAILURE() << s.status();
      return {};
    }
    return *std::move(s);
  }
  static bool WaitForCount(const std::string& method, absl::StatusCode code, double n) {
    for (int i = 0; i < 1000; ++i) {
      if (server_->metrics().RequestCount(method, code) >= n) return true;
      std::this_thread::sleep_for(milliseconds(10));
    }
    return false;
  }

  static std::string* dir_;
  static CloudPtr* map_;
  static CloudPtr* submap_;
  static Eigen::Isometry3d* truth_;
  static server::Server* server_;
  static client::RobotClient* client_;
  static Gate align_gate_;
  static Gate build_gate_;
};
std::string* ServiceTest::dir_ = nullptr;
CloudPtr* ServiceTest::map_ = nullptr;
CloudPtr* ServiceTest::submap_ = nullptr;
Eigen::Isometry3d* ServiceTest::truth_ = nullptr;
server::Server* ServiceTest::server_ = nullptr;
client::RobotClient* ServiceTest::client_ = nullptr;
Gate ServiceTest::align_gate_;
Gate ServiceTest::build_gate_;

TEST_F(ServiceTest, HealthIsServing) {
  auto serving = client_->IsServing();
  ASSERT_TRUE(serving.ok()) << serving.status();
  EXPECT_TRUE(*serving);
  EXPECT_TRUE(server_->serving());
}

TEST_F(ServiceTest, ListAndGetMapInfo) {
  auto maps = client_->ListMaps();
  ASSERT_TRUE(maps.ok()) << maps.status();
  ASSERT_EQ(maps->size(), 1u);
  const v1::MapInfo& m = (*maps)[0];
  EXPECT_EQ(m.map_id(), "site");
  EXPECT_EQ(m.state(), v1::MAP_STATE_READY);
  EXPECT_DOUBLE_EQ(m.progress(), 1.0);
  EXPECT_EQ(m.source(), "upload");
  EXPECT_EQ(m.input_points(), (*map_)->size());
  EXPECT_EQ(m.content_hash(), MapIndex::HashCloud(**map_));
  EXPECT_GT(m.descriptors(), 0u);
  EXPECT_EQ(m.preset(), "default");
  // No --voxel-size: the working voxel is chosen from the map's points.
  auto chosen = ChooseVoxelSize(**map_);
  ASSERT_TRUE(chosen.ok()) << chosen.status();
  EXPECT_DOUBLE_EQ(m.voxel_size(), *chosen);

  auto info = client_->GetMapInfo("site");
  ASSERT_TRUE(info.ok());
  EXPECT_EQ(info->map_id(), "site");
  EXPECT_EQ(client_->GetMapInfo("nope").status().code(), absl::StatusCode::kNotFound);
}

// The estimator modes on the wire: the estimator, the sub-map's gravity (4-DoF) and a position
// prior travel in AlignParams; bad values are INVALID_ARGUMENT.
TEST_F(ServiceTest, AlignTakesEstimatorGravityAndPrior) {
  client::AlignCall call;
  call.estimator = "clique";
  call.gravity = truth_->linear().transpose() * Eigen::Vector3d(0, 0, -9.81);  // sub-map frame
  PositionPrior prior;
  prior.position = truth_->translation();
  prior.radius = 20.0;
  call.prior = prior;
  auto reply = client_->Align("site", **submap_, call);
  ASSERT_TRUE(reply.ok()) << reply.status();
  ASSERT_FALSE(reply->hypotheses.empty());
  const PoseError e = ComputePoseError(reply->hypotheses[0].T_map_submap, *truth_);
  EXPECT_LT(e.translation, 0.3);
  EXPECT_LT(e.rotation, 2.0 * M_PI / 180.0);

  // A prior elsewhere on the site (the opposite corner, clear of the sub-map) leaves map
  // descriptors to match but no right match to find.
  client::AlignCall elsewhere;
  elsewhere.prior = prior;
  const bool small = testing::SmallInputs();
  elsewhere.prior->position =
      small ? Eigen::Vector3d(-7.5, 7.5, 0.0) : Eigen::Vector3d(-11.0, 11.0, 0.0);
  elsewhere.prior->radius = small ? 4.0 : 5.0;
  elsewhere.min_confidence = 0.0;  // every hypothesis the estimator found
  auto away = client_->Align("site", **submap_, elsewhere);
  ASSERT_TRUE(away.ok()) << away.status();
  EXPECT_GT(away->diagnostics.correspondences(), 0u);  // there was something to match
  for (const Hypothesis& h : away->hypotheses) {
    EXPECT_GT(ComputePoseError(h.T_map_submap, *truth_).translation, 3.0);
  }

  client::AlignCall bad;
  bad.estimator = "magic";
  EXPECT_EQ(client_->Align("site", **submap_, bad).status().code(),
            absl::StatusCode::kInvalidArgument);
  bad = client::AlignCall();
  bad.gravity = Eigen::Vector3d::Zero();
  EXPECT_EQ(client_->Align("site", **submap_, bad).status().code(),
            absl::StatusCode::kInvalidArgument);
  bad = client::AlignCall();
  bad.prior = prior;
  bad.prior->radius = 0.0;
  EXPECT_EQ(client_->Align("site", **submap_, bad).status().code(),
            absl::StatusCode::kInvalidArgument);
  // The client refuses those before sending; the server refuses them too, with BAD_PARAMS.
  for (int which = 0; which < 2; ++which) {
    std::vector<v1::AlignRequest> raw = Stream("site", **submap_);
    v1::AlignParams* p = raw.front().mutable_header()->mutable_params();
    if (which == 0) {
      p->mutable_gravity()->set_z(0.0);
    } else {
      p->mutable_prior()->set_radius(-1.0);
    }
    const absl::Status st = wire::FromGrpcStatus(RawAlign(raw));
    EXPECT_EQ(st.code(), absl::StatusCode::kInvalidArgument) << which << " " << st;
    EXPECT_EQ(wire::ErrorReason(st), wire::reason::kBadParams) << which;
  }
}

// The grid mode on the wire: "only" skips the descriptor stages (no correspondences, no descriptor
// time) and still finds the pose from the grid; "off" runs no grid search; an unknown mode is
// refused by the client and, sent raw, by the server (BAD_PARAMS).
TEST_F(ServiceTest, AlignTakesTheGridMode) {
  client::AlignCall only;
  only.grid_mode = "only";
  only.gravity = truth_->linear().transpose() * Eigen::Vector3d(0, 0, -9.81);  // the robot's IMU
  only.min_confidence = 0.0;
  auto grid = client_->Align("site", **submap_, only);
  ASSERT_TRUE(grid.ok()) << grid.status();
  EXPECT_EQ(grid->diagnostics.correspondences(), 0u);
  EXPECT_EQ(grid->timings_ms.descriptors, 0.0);
  EXPECT_GT(grid->diagnostics.grid_candidates(), 0u);
  ASSERT_FALSE(grid->hypotheses.empty());
  const PoseError e = ComputePoseError(grid->hypotheses[0].T_map_submap, *truth_);
  EXPECT_LT(e.translation, 0.3);
  EXPECT_LT(e.rotation, 2.0 * M_PI / 180.0);

  client::AlignCall off;
  off.grid_mode = "off";
  auto descriptors = client_->Align("site", **submap_, off);
  ASSERT_TRUE(descriptors.ok()) << descriptors.status();
  EXPECT_EQ(descriptors->diagnostics.grid_candidates(), 0u);
  EXPECT_GT(descriptors->diagnostics.correspondences(), 0u);

  client::AlignCall bad;
  bad.grid_mode = "sometimes";
  const absl::Status refused = client_->Align("site", **submap_, bad).status();
  EXPECT_EQ(refused.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(wire::ErrorReason(refused), wire::reason::kBadParams);
  // ONLY on a map indexed without the grid (a paper preset's): refused before anything runs.
  auto fpfh = MakePreset("fpfh");
  ASSERT_TRUE(fpfh.ok()) << fpfh.status();
  auto index = MapIndex::Build(**submap_, *fpfh);
  ASSERT_TRUE(index.ok()) << index.status();
  ASSERT_EQ(index->bev(), nullptr);
  server::MapSnapshot no_grid;
  no_grid.id = "no-grid";
  no_grid.state = server::MapState::kReady;
  no_grid.info = index->info();
  no_grid.index = std::make_shared<const MapIndex>(std::move(*index));
  v1::AlignParams params;
  EXPECT_TRUE(server::RequestAlignment(params, no_grid, server::ServerOptions()).ok());
  params.set_grid_mode(v1::GRID_MODE_ONLY);
  const absl::Status mismatch =
      server::RequestAlignment(params, no_grid, server::ServerOptions()).status();
  EXPECT_EQ(mismatch.code(), absl::StatusCode::kFailedPrecondition) << mismatch;
  EXPECT_EQ(wire::ErrorReason(mismatch), wire::reason::kParamsMismatch);

  std::vector<v1::AlignRequest> raw = Stream("site", **submap_);
  raw.front().mutable_header()->mutable_params()->set_grid_mode(static_cast<v1::GridMode>(42));
  const absl::Status st = wire::FromGrpcStatus(RawAlign(raw));
  EXPECT_EQ(st.code(), absl::StatusCode::kInvalidArgument) << st;
  EXPECT_EQ(wire::ErrorReason(st), wire::reason::kBadParams);
}

TEST_F(ServiceTest, AlignRecoversTheTruthAndMatchesTheLibrary) {
  client::AlignCall call;
  call.request_id = "test-42";
  auto reply = client_->Align("site", **submap_, call);
  ASSERT_TRUE(reply.ok()) << reply.status();
  EXPECT_EQ(reply->request_id, "test-42");
  EXPECT_EQ(reply->map_id, "site");
  EXPECT_EQ(reply->preset, "default");
  ASSERT_FALSE(reply->hypotheses.empty());
  const Hypothesis& best = reply->hypotheses[0];
  const PoseError e = ComputePoseError(best.T_map_submap, *truth_);
  EXPECT_LT(e.translation, 0.3);
  EXPECT_LT(e.rotation, 2.0 * M_PI / 180.0);
  EXPECT_GE(best.confidence, 0.9);  // measured: 1.0 (the server reports from 0.3)
  EXPECT_EQ(reply->diagnostics.submap_points(), (*submap_)->size());
  EXPECT_GT(reply->timings_ms.total, 0.0);

  // The same answer as the library on the same input, to the last bit (seeded search and
  // RANSAC; the proto carries doubles).
  auto options = MakePresetForMap("default", **map_);
  ASSERT_TRUE(options.ok()) << options.status();
  auto snap = server_->maps().Get("site");
  auto direct = Align(*snap->index, **submap_, *options);
  ASSERT_TRUE(direct.ok());
  ASSERT_FALSE(direct->hypotheses.empty());
  EXPECT_TRUE(best.T_map_submap.isApprox(direct->hypotheses[0].T_map_submap, 1e-12));
  EXPECT_EQ(best.confidence, direct->hypotheses[0].confidence);
  EXPECT_GE(server_->metrics().RequestCount("Align", absl::StatusCode::kOk), 1.0);
}

TEST_F(ServiceTest, AlignWithSmallChunksAndRequestOptions) {
  client::RobotClientOptions small_chunks;
  small_chunks.timeout = milliseconds(60000);
  small_chunks.chunk_points = 100;
  auto small =
      client::RobotClient::Connect("127.0.0.1:" + std::to_string(server_->port()), small_chunks);
  client::AlignCall call;
  call.preset = "default";
  call.max_hypotheses = 1;
  call.min_confidence = 0.0;
  auto reply = small->Align("site", **submap_, call);
  ASSERT_TRUE(reply.ok()) << reply.status();
  EXPECT_LE(reply->hypotheses.size(), 1u);
}

TEST_F(ServiceTest, AlignRejectsMalformedStreams) {
  const Cloud& sub = **submap_;
  const v1::CloudHeader good = wire::MakeCloudHeader(sub);
  auto code = [](const grpc::Status& s) { return s.error_code(); };

  EXPECT_EQ(code(RawAlign({})), grpc::StatusCode::INVALID_ARGUMENT);  // empty stream
  v1::CloudHeader none;
  EXPECT_EQ(code(RawAlign({Header("site", none)})), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_EQ(code(RawAlign({Chunk(sub, 0, 10)})), grpc::StatusCode::INVALID_ARGUMENT);  // no header
  EXPECT_EQ(code(RawAlign({Header("site", good), Header("site", good)})),
            grpc::StatusCode::INVALID_ARGUMENT);

  // Fewer points than announced, and more.
  EXPECT_EQ(code(RawAlign({Header("site", good), Chunk(sub, 0, 100)})),
            grpc::StatusCode::INVALID_ARGUMENT);
  v1::CloudHeader fewer = good;
  fewer.set_point_count(10);
  EXPECT_EQ(code(RawAlign({Header("site", fewer), Chunk(sub, 0, 100)})),
            grpc::StatusCode::INVALID_ARGUMENT);

  // A partial point.
  v1::AlignRequest partial = Chunk(sub, 0, 10);
  partial.mutable_chunk()->mutable_points()->pop_back();
  EXPECT_EQ(code(RawAlign({Header("site", good), partial})), grpc::StatusCode::INVALID_ARGUMENT);

  // Bad checksum: one flipped byte in transit.
  std::vector<v1::AlignRequest> flipped = Stream("site", sub);
  (*flipped[1].mutable_chunk()->mutable_points())[5] ^= 0x01;
  const grpc::Status s = RawAlign(flipped);
  EXPECT_EQ(code(s), grpc::StatusCode::DATA_LOSS);
  EXPECT_NE(s.error_message().find("checksum"), std::string::npos) << s.error_message();

  // NaN-only.
  Cloud nans;
  for (int i = 0; i < 50; ++i) nans.push_back(PointT(NAN, NAN, NAN));
  const grpc::Status n = RawAlign(Stream("site", nans));
  EXPECT_EQ(code(n), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(n.error_message().find("finite"), std::string::npos) << n.error_message();

  // Bad request options.
  std::vector<v1::AlignRequest> bad_voxel = Stream("site", sub);
  bad_voxel[0].mutable_header()->mutable_params()->set_voxel_size(-1.0);
  EXPECT_EQ(code(RawAlign(bad_voxel)), grpc::StatusCode::INVALID_ARGUMENT);
  std::vector<v1::AlignRequest> bad_preset = Stream("site", sub);
  bad_preset[0].mutable_header()->mutable_params()->set_preset("no-such-preset");
  EXPECT_EQ(code(RawAlign(bad_preset)), grpc::StatusCode::INVALID_ARGUMENT);
}

TEST_F(ServiceTest, AlignStatusesForMapsAndLimits) {
  const Cloud& sub = **submap_;
  EXPECT_EQ(RawAlign(Stream("unknown", sub)).error_code(), grpc::StatusCode::NOT_FOUND);

  // Other feature parameters than the map's index.
  std::vector<v1::AlignRequest> other = Stream("site", sub);
  other[0].mutable_header()->mutable_params()->set_preset("shot");
  EXPECT_EQ(RawAlign(other).error_code(), grpc::StatusCode::FAILED_PRECONDITION);

  // Too many points announced (the server allows 200000).
  v1::CloudHeader huge = wire::MakeCloudHeader(sub);
  huge.set_point_count(5'000'000);
  EXPECT_EQ(RawAlign({Header("site", huge)}).error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);

  // A message above the receive limit (1 MiB here).
  Cloud big;
  for (int i = 0; i < 100000; ++i) big.push_back(PointT(i * 0.01f, 0, 0));
  EXPECT_EQ(RawAlign({Header("site", wire::MakeCloudHeader(big)), Chunk(big, 0, big.size())})
                .error_code(),
            grpc::StatusCode::RESOURCE_EXHAUSTED);
}

TEST_F(ServiceTest, AlignCancelledMidStream) {
  const Cloud& sub = **submap_;
  const double before = server_->metrics().RequestCount("Align", absl::StatusCode::kCancelled);
  grpc::ClientContext ctx;
  v1::AlignResponse resp;
  auto w = client_->alignment_stub().Align(&ctx, &resp);
  ASSERT_TRUE(w->Write(Header("site", wire::MakeCloudHeader(sub))));
  ASSERT_TRUE(w->Write(Chunk(sub, 0, 1000)));
  ctx.TryCancel();
  EXPECT_EQ(w->Finish().error_code(), grpc::StatusCode::CANCELLED);
  // The server saw it as cancelled too, and is still fine.
  EXPECT_TRUE(WaitForCount("Align", absl::StatusCode::kCancelled, before + 1));
  EXPECT_TRUE(client_->Align("site", sub).ok());
}

TEST_F(ServiceTest, FullQueueAnswersResourceExhaustedAtOnce) {
  // One worker, no queue: hold the first alignment at the hook, the second is refused.
  align_gate_.Close();
  absl::StatusOr<client::AlignReply> first = absl::UnknownError("not run");
  std::thread t([&] { first = client_->Align("site", **submap_); });
  align_gate_.WaitForWaiters(1);
  auto second = client_->Align("site", **submap_);
  EXPECT_EQ(second.status().code(), absl::StatusCode::kResourceExhausted) << second.status();
  // "Busy, retry later": the reason and the server's retry delay (--busy-retry-delay, 1 s).
  EXPECT_EQ(wire::ErrorReason(second.status()), "QUEUE_FULL");
  EXPECT_EQ(wire::RetryDelay(second.status()), milliseconds(1000));
  // A client that retries gives up after its attempts, with the same refusal.
  client::RobotClientOptions retrying;
  retrying.retry.max_attempts = 2;
  retrying.retry.max_delay = milliseconds(10);
  auto patient =
      client::RobotClient::Connect("127.0.0.1:" + std::to_string(server_->port()), retrying);
  auto third = patient->Align("site", **submap_);
  EXPECT_EQ(wire::ErrorReason(third.status()), "QUEUE_FULL") << third.status();
  align_gate_.Open();
  t.join();
  EXPECT_TRUE(first.ok()) << first.status();
}

TEST_F(ServiceTest, FullPoolRefusesAtTheHeaderBeforeThePointsTravel) {
  align_gate_.Close();
  absl::StatusOr<client::AlignReply> first = absl::UnknownError("not run");
  std::thread t([&] { first = client_->Align("site", **submap_); });
  align_gate_.WaitForWaiters(1);
  // Only the header is sent and the stream stays open: a server that waited for the points would
  // answer only at the deadline.
  grpc::ClientContext ctx;
  ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(20));
  v1::AlignResponse response;
  auto w = client_->alignment_stub().Align(&ctx, &response);
  ASSERT_TRUE(w->Write(Header("site", wire::MakeCloudHeader(**submap_))));
  const grpc::Status s = w->Finish();
  EXPECT_EQ(s.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED) << s.error_message();
  align_gate_.Open();
  t.join();
  EXPECT_TRUE(first.ok()) << first.status();
  EXPECT_TRUE(client_->Align("site", **submap_).ok());  // the slot is free again
}

TEST_F(ServiceTest, DeadlineIsCheckedBetweenStages) {
  align_gate_.Close();
  const double before =
      server_->metrics().RequestCount("Align", absl::StatusCode::kDeadlineExceeded);
  client::AlignCall call;
  call.timeout = milliseconds(1500);
  absl::StatusOr<client::AlignReply> r = absl::UnknownError("not run");
  std::thread t([&] { r = client_->Align("site", **submap_, call); });
  align_gate_.WaitForWaiters(1);  // the job is on the worker, held before the pipeline
  t.join();                       // the client gave up at its deadline
  EXPECT_EQ(r.status().code(), absl::StatusCode::kDeadlineExceeded);
  align_gate_.Open();  // the pipeline starts after the deadline: stops at once
  EXPECT_TRUE(WaitForCount("Align", absl::StatusCode::kDeadlineExceeded, before + 1));
}

TEST_F(ServiceTest, MapNotReadyUntilBuiltThenCachedForTheNextServer) {
  const scrape::Scrape cache_before = ScrapeMetrics();
  build_gate_.Close();
  auto loading = client_->LoadMap("file-map", *dir_ + "/map.pcd");
  ASSERT_TRUE(loading.ok()) << loading.status();
  EXPECT_EQ(loading->state(), v1::MAP_STATE_LOADING);
  build_gate_.WaitForWaiters(1);
  auto info = client_->GetMapInfo("file-map");
  ASSERT_TRUE(info.ok());
  EXPECT_EQ(info->state(), v1::MAP_STATE_LOADING);
  const grpc::Status s = RawAlign(Stream("file-map", **submap_));
  EXPECT_EQ(s.error_code(), grpc::StatusCode::FAILED_PRECONDITION);
  EXPECT_NE(s.error_message().find("loading"), std::string::npos) << s.error_message();
  build_gate_.Open();
  auto done = server_->maps().WaitSettled("file-map");
  ASSERT_TRUE(done.ok());
  ASSERT_EQ(done->state, server::MapState::kReady) << done->error;
  // The uploaded "site" has the same points and parameters: its cache entry is reused.
  EXPECT_TRUE(done->from_cache);
  EXPECT_EQ(done->source, *dir_ + "/map.pcd");
  const scrape::Scrape cache_after = ScrapeMetrics();
  EXPECT_EQ(cache_after.Sum("mapalign_index_cache_hits_total") -
                cache_before.Sum("mapalign_index_cache_hits_total"),
            1.0);
  EXPECT_EQ(cache_after.Sum("mapalign_index_cache_misses_total"),
            cache_before.Sum("mapalign_index_cache_misses_total"));
  // A new server with the same cache dir loads it from the cache too, and health stays
  // NOT_SERVING until the map is READY.
  server::ServerOptions o;
  o.listen = "127.0.0.1:0";
  o.metrics = "127.0.0.1:0";
  o.cache_dir = *dir_ + "/cache";
  o.maps.push_back({"again", *dir_ + "/map.pcd"});
  Gate hold;
  hold.Close();
  server::ServerHooks hooks;
  hooks.before_build = [&hold](const std::string&) { hold.Pass(); };
  auto second = server::Server::Start(o, hooks);
  ASSERT_TRUE(second.ok()) << second.status();
  auto c2 = client::RobotClient::Connect("127.0.0.1:" + std::to_string((*second)->port()));
  hold.WaitForWaiters(1);
  auto serving = c2->IsServing();
  ASSERT_TRUE(serving.ok()) << serving.status();
  EXPECT_FALSE(*serving);
  hold.Open();
  auto again = (*second)->maps().WaitSettled("again");
  ASSERT_TRUE(again.ok());
  EXPECT_EQ(again->state, server::MapState::kReady);
  EXPECT_TRUE(again->from_cache);
  // Its own metrics: one hit, no miss.
  const scrape::Scrape second_metrics = ScrapeMetrics((*second)->metrics_port());
  EXPECT_EQ(second_metrics.Sum("mapalign_index_cache_hits_total"), 1.0);
  EXPECT_EQ(second_metrics.Sum("mapalign_index_cache_misses_total"), 0.0);
  EXPECT_EQ(second_metrics.Matching("mapalign_index_cache_misses_total").size(), 3u);  // by reason
  EXPECT_TRUE(c2->WaitForServing(milliseconds(30000)).ok());
  auto via_rpc = c2->GetMapInfo("again");
  ASSERT_TRUE(via_rpc.ok());
  EXPECT_TRUE(via_rpc->from_cache());
  EXPECT_TRUE(c2->Align("again", **submap_).ok());
}

TEST_F(ServiceTest, LoadMapErrors) {
  EXPECT_EQ(client_->LoadMap("x", *dir_ + "/missing.pcd").status().code(),
            absl::StatusCode::kNotFound);
  EXPECT_EQ(client_->LoadMap("bad id!", *dir_ + "/map.pcd").status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(client_->LoadMap("", *dir_ + "/map.pcd").status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(client_->LoadMap("site", *dir_ + "/map.pcd").status().code(),
            absl::StatusCode::kAlreadyExists);
  // A file that is not a point cloud: accepted, then FAILED with the reason.
  std::ofstream(*dir_ + "/garbage.ply") << "ply\nformat nonsense\n";
  ASSERT_TRUE(client_->LoadMap("garbage", *dir_ + "/garbage.ply").ok());
  auto failed = server_->maps().WaitSettled("garbage");
  ASSERT_TRUE(failed.ok());
  EXPECT_EQ(failed->state, server::MapState::kFailed);
  EXPECT_FALSE(failed->error.empty());
  auto info = client_->GetMapInfo("garbage");
  EXPECT_EQ(info->state(), v1::MAP_STATE_FAILED);
  const grpc::Status s = RawAlign(Stream("garbage", **submap_));
  EXPECT_EQ(s.error_code(), grpc::StatusCode::FAILED_PRECONDITION);
}

TEST_F(ServiceTest, UploadMapErrors) {
  EXPECT_EQ(client_->UploadMap("site", **submap_).status().code(),
            absl::StatusCode::kAlreadyExists);
  Cloud empty;
  EXPECT_EQ(client_->UploadMap("empty", empty).status().code(), absl::StatusCode::kInvalidArgument);
  Cloud nans;
  for (int i = 0; i < 50; ++i) nans.push_back(PointT(NAN, 0, 0));
  EXPECT_EQ(client_->UploadMap("nans", nans).status().code(), absl::StatusCode::kInvalidArgument);

  // Bad checksum on a raw stream.
  grpc::ClientContext ctx;
  v1::MapInfo info;
  auto w = client_->map_stub().UploadMap(&ctx, &info);
  v1::UploadMapRequest h;
  h.mutable_header()->set_map_id("corrupt");
  *h.mutable_header()->mutable_cloud() = wire::MakeCloudHeader(**submap_);
  h.mutable_header()->mutable_cloud()->set_checksum_fnv1a64(1);
  ASSERT_TRUE(w->Write(h));
  v1::UploadMapRequest c;
  wire::AppendPointBytes(**submap_, 0, (*submap_)->size(), c.mutable_chunk()->mutable_points());
  w->Write(c);  // one large chunk; may exceed the receive limit, which is refused as well
  w->WritesDone();
  const grpc::Status s = w->Finish();
  EXPECT_TRUE(s.error_code() == grpc::StatusCode::DATA_LOSS ||
              s.error_code() == grpc::StatusCode::RESOURCE_EXHAUSTED)
      << s.error_message();
  EXPECT_EQ(client_->GetMapInfo("corrupt").status().code(), absl::StatusCode::kNotFound);
}

// A minimal uncompressed LAS 1.2 (point format 0, mm resolution) of `cloud` moved by `shift`: the
// only format whose double coordinates the reader recentres.
void WriteLas(const std::string& path, const Cloud& cloud, const Eigen::Vector3d& shift) {
  std::vector<char> buf(227 + 20 * cloud.size(), 0);
  auto put = [&](std::size_t at, auto v) { std::memcpy(buf.data() + at, &v, sizeof(v)); };
  std::memcpy(buf.data(), "LASF", 4);
  buf[24] = 1;
  buf[25] = 2;
  put(94, std::uint16_t{227});
  put(96, std::uint32_t{227});
  buf[104] = 0;
  put(105, std::uint16_t{20});
  put(107, static_cast<std::uint32_t>(cloud.size()));
  Eigen::Vector3d lo = Eigen::Vector3d::Constant(1e300), hi = -lo;
  for (const PointT& p : cloud) {
    const Eigen::Vector3d q = p.getVector3fMap().cast<double>() + shift;
    lo = lo.cwiseMin(q);
    hi = hi.cwiseMax(q);
  }
  for (int a = 0; a < 3; ++a) {
    put(131 + 8 * a, 0.001);
    put(155 + 8 * a, shift[a]);
    put(179 + 16 * a, hi[a]);
    put(187 + 16 * a, lo[a]);
  }
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    const float xyz[3] = {cloud[i].x, cloud[i].y, cloud[i].z};
    for (int a = 0; a < 3; ++a) {
      put(227 + 20 * i + 4 * a, static_cast<std::int32_t>(std::lround(xyz[a] / 0.001)));
    }
    buf[227 + 20 * i + 14] = 0x09;
  }
  std::ofstream(path, std::ios::binary).write(buf.data(), static_cast<std::streamsize>(buf.size()));
}

// Map and sub-map files far from the origin are recentred when read (map by the server, sub-map by
// the client); the answer must come back in the files' own frames. Compared with the library on the
// server's own index (the same FLANN forest), so the check holds whether or not a pose is found.
TEST_F(ServiceTest, FarFromOriginFilesAnswerInTheFilesFrame) {
  const Eigen::Vector3d map_shift(250000.0, -120000.0, 300.0), sub_shift(-40000.0, 7000.0, 10.0);
  WriteLas(*dir_ + "/far_map.las", **map_, map_shift);
  WriteLas(*dir_ + "/far_sub.las", **submap_, sub_shift);
  ASSERT_TRUE(client_->LoadMap("far", *dir_ + "/far_map.las").ok());
  auto snap = server_->maps().WaitSettled("far");
  ASSERT_TRUE(snap.ok());
  ASSERT_EQ(snap->state, server::MapState::kReady) << snap->error;
  EXPECT_GT(snap->offset.norm(), 1000.0);
  // The sub-map file is read as the CLI reads it (recentred: float32 keeps millimetres), and its
  // answers are moved back into the file's frame.
  auto sub = LoadCloud(*dir_ + "/far_sub.las");
  ASSERT_TRUE(sub.ok());
  EXPECT_GT(sub->offset.norm(), 1000.0);
  auto reply = client_->Align("far", *sub->cloud);
  ASSERT_TRUE(reply.ok()) << reply.status();
  for (Hypothesis& h : reply->hypotheses) {
    h.T_map_submap = h.T_map_submap * Eigen::Translation3d(-sub->offset);
  }
  auto direct = Align(*snap->index, *sub->cloud, *MakePreset("default"));
  ASSERT_TRUE(direct.ok());
  ASSERT_EQ(reply->hypotheses.size(), direct->hypotheses.size());
  for (std::size_t i = 0; i < direct->hypotheses.size(); ++i) {
    const Eigen::Isometry3d expected = Eigen::Translation3d(snap->offset) *
                                       direct->hypotheses[i].T_map_submap *
                                       Eigen::Translation3d(-sub->offset);
    EXPECT_TRUE(reply->hypotheses[i].T_map_submap.isApprox(expected, 1e-9)) << i;
  }
  // And the pose is the truth moved into the files' frames. The error is measured at the data: the
  // sub-map file's origin lies 40 km from its points, where a 0.01 deg rotation error alone moves
  // the origin by 7 m while every point is placed within millimetres.
  ASSERT_FALSE(reply->hypotheses.empty());
  const Eigen::Isometry3d truth =
      Eigen::Translation3d(map_shift) * *truth_ * Eigen::Translation3d(-sub_shift);
  const PoseError e = ComputePoseErrorAt(reply->hypotheses[0].T_map_submap, truth, sub->offset);
  EXPECT_LT(e.translation, 0.1);
  EXPECT_LT(e.rotation, 1.0 * M_PI / 180.0);
}

// A robot drives through the site: four scans, each in its own sensor frame, with odometry poses
// in an odometry frame that is an unknown rigid motion away from the map.
// `n` scans of the test site along a line in x (each a 9 m crop in its own frame), with their
// odometry poses under T_map_odom.
std::vector<client::LocalizeScan> SiteScans(const Eigen::Isometry3d& T_map_odom, int n) {
  std::vector<client::LocalizeScan> scans;
  for (int i = 0; i < n; ++i) {
    const double x = -6.0 + 12.0 * i / std::max(1, n - 1);
    SceneParams sp = Site();
    sp.noise_seed = 100 + i;
    sp.spacing = 0.15;
    sp.crop_centre = Eigen::Vector2d(x, -0.5 * i);
    sp.crop_radius = 9.0;
    auto crop = MakeStructuredScene(sp);
    if (!crop.ok()) return {};
    const Eigen::Isometry3d T_map_scan = Eigen::Translation3d(x, -0.5 * i, 0.5) *
                                         Eigen::AngleAxisd(0.3 * i, Eigen::Vector3d::UnitZ());
    client::LocalizeScan scan;
    scan.seq = static_cast<std::uint64_t>(i);
    scan.stamp = i;
    scan.T_odom_scan = T_map_odom.inverse() * T_map_scan;
    scan.points = ToPoints(*TransformCloud(**crop, T_map_scan.inverse()));
    scans.push_back(scan);
  }
  return scans;
}

TEST_F(ServiceTest, LocalizeConvergesOnASimulatedRun) {
  const Eigen::Isometry3d T_map_odom = RandomTransform(23, 6.0);
  const std::vector<client::LocalizeScan> scans = SiteScans(T_map_odom, 4);
  ASSERT_EQ(scans.size(), 4u);
  std::size_t next = 0;
  std::vector<client::LocalizeUpdate> updates;
  const absl::Status s = client_->Localize(
      "site",
      [&]() -> std::optional<client::LocalizeScan> {
        if (next >= scans.size()) return std::nullopt;
        return scans[next++];
      },
      [&](const client::LocalizeUpdate& u) { updates.push_back(u); });
  ASSERT_TRUE(s.ok()) << s;
  ASSERT_FALSE(updates.empty());
  const client::LocalizeUpdate& last = updates.back();
  EXPECT_EQ(last.seq, 3u);  // the final alignment covers every scan
  EXPECT_EQ(last.scans, 4u);
  for (std::size_t i = 1; i < updates.size(); ++i) EXPECT_GT(updates[i].seq, updates[i - 1].seq);
  ASSERT_FALSE(last.hypotheses.empty());
  const PoseError e = ComputePoseError(last.hypotheses[0].T_map_submap, T_map_odom);
  EXPECT_LT(e.translation, 3.0);
  EXPECT_LT(e.rotation, 5.0 * M_PI / 180.0);
}

// The tracker's stability rule on the wire: a scan is sent only once the previous one's update
// has arrived, so that each update aligns one more scan; the same leading answer for 4 updates
// running is then `settled`, first, at >= 0.97, and never before the 4th update.
TEST_F(ServiceTest, LocalizeSettlesAPlacementThatStaysPut) {
  const Eigen::Isometry3d T_map_odom = RandomTransform(29, 6.0);
  const std::vector<client::LocalizeScan> scans = SiteScans(T_map_odom, 6);
  ASSERT_EQ(scans.size(), 6u);
  std::mutex mu;
  std::condition_variable cv;
  std::size_t next = 0;
  std::vector<client::LocalizeUpdate> updates;
  const absl::Status s = client_->Localize(
      "site",
      [&]() -> std::optional<client::LocalizeScan> {
        std::unique_lock<std::mutex> lock(mu);
        // Bounded: an update that never comes fails the count below, not the test's time.
        cv.wait_for(lock, std::chrono::seconds(30), [&] { return updates.size() >= next; });
        if (next >= scans.size()) return std::nullopt;
        return scans[next++];
      },
      [&](const client::LocalizeUpdate& u) {
        std::lock_guard<std::mutex> lock(mu);
        updates.push_back(u);
        cv.notify_all();
      });
  ASSERT_TRUE(s.ok()) << s;
  ASSERT_EQ(updates.size(), scans.size());
  for (std::size_t i = 0; i < updates.size(); ++i) {
    ASSERT_FALSE(updates[i].hypotheses.empty()) << i;
    const Hypothesis& best = updates[i].hypotheses[0];
    const PoseError e = ComputePoseError(best.T_map_submap, T_map_odom);
    EXPECT_LT(e.translation, 3.0) << i;
    EXPECT_EQ(best.settled, i >= 3) << i;
    if (best.settled) {
      EXPECT_GE(best.confidence, 0.97 - 1e-12) << i;
    }
    for (std::size_t k = 1; k < updates[i].hypotheses.size(); ++k) {
      EXPECT_FALSE(updates[i].hypotheses[k].settled) << i << " " << k;
    }
  }
}

TEST_F(ServiceTest, LocalizeRejectsBadSessions) {
  auto one_scan = [&](std::uint64_t seq) {
    client::LocalizeScan scan;
    scan.seq = seq;
    scan.points = ToPoints(**submap_);
    return scan;
  };
  auto ignore = [](const client::LocalizeUpdate&) {};
  EXPECT_EQ(client_
                ->Localize(
                    "nope", [] { return std::optional<client::LocalizeScan>(); }, ignore)
                .code(),
            absl::StatusCode::kNotFound);
  // Sequence numbers must increase.
  int sent = 0;
  const absl::Status s = client_->Localize(
      "site",
      [&]() -> std::optional<client::LocalizeScan> {
        if (sent >= 2) return std::nullopt;
        return one_scan(sent++ == 0 ? 5 : 4);
      },
      ignore);
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument) << s;
  // No start message.
  grpc::ClientContext ctx;
  auto stream = client_->alignment_stub().Localize(&ctx);
  v1::LocalizeRequest scan;
  scan.mutable_scan()->set_seq(1);
  stream->Write(scan);
  stream->WritesDone();
  v1::LocalizeResponse resp;
  while (stream->Read(&resp)) {
  }
  EXPECT_EQ(stream->Finish().error_code(), grpc::StatusCode::INVALID_ARGUMENT);
}

// Prometheus by convention, on a real scrape of /metrics: the stages of an Align add up to its
// pipeline time, the queue wait and the request's wall time are metrics of their own, each
// answer's best confidence is counted once, map sizes are one quantity a metric, and the build
// is named.
TEST_F(ServiceTest, MetricsOfAnAlignFollowPrometheusConventions) {
  const scrape::Scrape before = ScrapeMetrics();
  auto reply = client_->Align("site", **submap_);
  ASSERT_TRUE(reply.ok()) << reply.status();
  const scrape::Scrape after = ScrapeMetrics();
  auto delta = [&](const std::string& name, const std::map<std::string, std::string>& labels) {
    return after.Sum(name, labels) - before.Sum(name, labels);
  };
  const StageTimings& t = reply->timings_ms;
  const std::pair<const char*, double> stages[] = {
      {"preprocessing", t.preprocessing}, {"keypoints", t.keypoints},
      {"descriptors", t.descriptors},     {"matching", t.matching},
      {"estimation", t.estimation},       {"refinement", t.refinement}};
  for (const auto& [stage, ms] : stages) {
    const std::map<std::string, std::string> l = {{"method", "Align"}, {"stage", stage}};
    EXPECT_EQ(delta("mapalign_align_duration_seconds_count", l), 1.0) << stage;
    EXPECT_NEAR(delta("mapalign_align_duration_seconds_sum", l), ms / 1000.0, 1e-6) << stage;
  }
  // Summed over the stages (with "other", the time between them): the pipeline's total.
  EXPECT_GT(t.total, 0.0);
  EXPECT_NEAR(delta("mapalign_align_duration_seconds_sum", {{"method", "Align"}}), t.total / 1000.0,
              1e-6);
  for (const scrape::Sample& sample : after.Matching("mapalign_align_duration_seconds_count")) {
    EXPECT_NE(sample.labels.at("stage"), "queue");
    EXPECT_NE(sample.labels.at("stage"), "total");
  }
  EXPECT_TRUE(after.Matching("mapalign_align_stage_duration_seconds_count").empty());
  // Waiting for a worker: its own histogram, the answer's queue_ms.
  EXPECT_EQ(delta("mapalign_queue_wait_seconds_count", {{"method", "Align"}}), 1.0);
  EXPECT_NEAR(delta("mapalign_queue_wait_seconds_sum", {{"method", "Align"}}),
              reply->queue_ms / 1000.0, 1e-6);
  // The RPC: counted once, its wall time with the unary RPCs; the long streams apart, with
  // buckets up to hours.
  EXPECT_EQ(delta("mapalign_requests_total", {{"method", "Align"}, {"code", "OK"}}), 1.0);
  EXPECT_EQ(delta("mapalign_request_duration_seconds_count", {{"method", "Align"}, {"code", "OK"}}),
            1.0);
  for (const char* stream : {"UploadMap", "GetOctoMap", "Localize", "WatchOctoMap"}) {
    EXPECT_TRUE(
        after.Matching("mapalign_request_duration_seconds_count", {{"method", stream}}).empty())
        << stream;
  }
  EXPECT_GE(after.Sum("mapalign_stream_duration_seconds_count", {{"method", "UploadMap"}}), 1.0);
  EXPECT_EQ(after
                .Matching("mapalign_stream_duration_seconds_bucket",
                          {{"method", "UploadMap"}, {"code", "OK"}, {"le", "14400"}})
                .size(),
            1u);
  // The answer's best confidence, once.
  ASSERT_FALSE(reply->hypotheses.empty());
  const double best = reply->hypotheses[0].confidence;
  EXPECT_EQ(delta("mapalign_answer_confidence_ratio_count", {{"method", "Align"}}), 1.0);
  EXPECT_NEAR(delta("mapalign_answer_confidence_ratio_sum", {{"method", "Align"}}), best, 1e-9);
  EXPECT_EQ(delta("mapalign_answer_confidence_ratio_bucket", {{"method", "Align"}, {"le", "1"}}),
            1.0);
  EXPECT_EQ(delta("mapalign_answers_without_hypothesis_total", {{"method", "Align"}}), 0.0);
  // Map sizes: points by kind, descriptors apart.
  auto info = client_->GetMapInfo("site");
  ASSERT_TRUE(info.ok()) << info.status();
  EXPECT_EQ(after.Sum("mapalign_map_points", {{"map_id", "site"}, {"kind", "input"}}),
            static_cast<double>(info->input_points()));
  EXPECT_EQ(after.Sum("mapalign_map_points", {{"map_id", "site"}, {"kind", "voxel"}}),
            static_cast<double>(info->voxel_points()));
  EXPECT_EQ(after.Matching("mapalign_map_points", {{"map_id", "site"}}).size(), 2u);
  EXPECT_EQ(after.Sum("mapalign_map_descriptors", {{"map_id", "site"}}),
            static_cast<double>(info->descriptors()));
  // The build: 1, with this build's version and commit.
  const auto build = after.Matching("mapalign_build_info");
  ASSERT_EQ(build.size(), 1u);
  EXPECT_EQ(build[0].value, 1.0);
  EXPECT_EQ(build[0].labels.at("version"), MAPALIGN_VERSION);
  EXPECT_EQ(build[0].labels.at("commit"), BuildCommit());
  EXPECT_TRUE(std::regex_match(build[0].labels.at("commit"), std::regex("unknown|[0-9a-f]{7,40}")))
      << build[0].labels.at("commit");
  // Conventions: counters end in _total; every family has a TYPE.
  for (const auto& [name, type] : after.types) {
    if (type == "counter") {
      EXPECT_TRUE(name.size() > 6 && name.substr(name.size() - 6) == "_total") << name;
    }
  }
  EXPECT_EQ(after.types.at("mapalign_align_duration_seconds"), "histogram");
  EXPECT_EQ(after.types.at("mapalign_localize_sessions_in_flight"), "gauge");
}

// An answer with no hypothesis is counted apart from the confidence histogram: a prior far from
// the sub-map's true place leaves nothing the server reports.
TEST_F(ServiceTest, MetricsCountAnAnswerWithoutHypothesis) {
  const scrape::Scrape before = ScrapeMetrics();
  client::AlignCall call;
  PositionPrior prior;
  const bool small = testing::SmallInputs();
  prior.position = small ? Eigen::Vector3d(-7.5, 7.5, 0.0) : Eigen::Vector3d(-11.0, 11.0, 0.0);
  prior.radius = small ? 4.0 : 5.0;
  call.prior = prior;
  call.min_confidence = 0.99;
  auto reply = client_->Align("site", **submap_, call);
  ASSERT_TRUE(reply.ok()) << reply.status();
  const scrape::Scrape after = ScrapeMetrics();
  auto delta = [&](const std::string& name) {
    return after.Sum(name, {{"method", "Align"}}) - before.Sum(name, {{"method", "Align"}});
  };
  EXPECT_TRUE(reply->hypotheses.empty()) << reply->hypotheses[0].confidence;
  EXPECT_EQ(delta("mapalign_answers_without_hypothesis_total"),
            reply->hypotheses.empty() ? 1.0 : 0.0);
  EXPECT_EQ(delta("mapalign_answer_confidence_ratio_count") +
                delta("mapalign_answers_without_hypothesis_total"),
            1.0);
}

// Sessions in flight: 1 while a Localize session is open (it has answered, and the client has not
// half-closed), 0 once the client has its status; each update is one answer and one alignment.
TEST_F(ServiceTest, MetricsCountLocalizeSessionsInFlightAndTheirAnswers) {
  const scrape::Scrape before = ScrapeMetrics();
  EXPECT_EQ(before.Sum("mapalign_localize_sessions_in_flight"), 0.0);
  grpc::ClientContext ctx;
  ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(120));
  auto stream = client_->alignment_stub().Localize(&ctx);
  v1::LocalizeRequest start;
  start.mutable_start()->set_map_id("site");
  ASSERT_TRUE(stream->Write(start));
  v1::LocalizeRequest scan;
  scan.mutable_scan()->set_seq(1);
  wire::PoseToProto(Eigen::Isometry3d::Identity(), scan.mutable_scan()->mutable_t_odom_scan());
  *scan.mutable_scan()->mutable_cloud() = wire::MakeCloudHeader(**submap_);
  wire::AppendPointBytes(**submap_, 0, (*submap_)->size(), scan.mutable_scan()->mutable_points());
  ASSERT_TRUE(stream->Write(scan));
  std::vector<v1::LocalizeResponse> updates(1);
  ASSERT_TRUE(stream->Read(&updates[0])) << stream->Finish().error_message();
  const scrape::Scrape during = ScrapeMetrics();
  EXPECT_EQ(during.Sum("mapalign_localize_sessions_in_flight"), 1.0);
  stream->WritesDone();
  for (v1::LocalizeResponse r; stream->Read(&r);) updates.push_back(r);
  const grpc::Status status = stream->Finish();
  ASSERT_TRUE(status.ok()) << status.error_message();
  const scrape::Scrape after = ScrapeMetrics();
  EXPECT_EQ(after.Sum("mapalign_localize_sessions_in_flight"), 0.0);
  auto delta = [&](const std::string& name, const std::map<std::string, std::string>& labels) {
    return after.Sum(name, labels) - before.Sum(name, labels);
  };
  const std::map<std::string, std::string> localize = {{"method", "Localize"}};
  const double n = static_cast<double>(updates.size());
  EXPECT_EQ(delta("mapalign_answer_confidence_ratio_count", localize) +
                delta("mapalign_answers_without_hypothesis_total", localize),
            n);
  double with_hypothesis = 0.0, best_sum = 0.0;
  for (const v1::LocalizeResponse& u : updates) {
    if (u.hypotheses_size() == 0) continue;
    ++with_hypothesis;
    best_sum += u.hypotheses(0).confidence();
  }
  EXPECT_EQ(delta("mapalign_answer_confidence_ratio_count", localize), with_hypothesis);
  EXPECT_NEAR(delta("mapalign_answer_confidence_ratio_sum", localize), best_sum, 1e-9);
  EXPECT_EQ(delta("mapalign_align_duration_seconds_count",
                  {{"method", "Localize"}, {"stage", "matching"}}),
            n);
  EXPECT_EQ(delta("mapalign_queue_wait_seconds_count", localize), n);
  // A session's wall time is a stream's, not a request's.
  EXPECT_EQ(
      delta("mapalign_stream_duration_seconds_count", {{"method", "Localize"}, {"code", "OK"}}),
      1.0);
  EXPECT_TRUE(
      after.Matching("mapalign_request_duration_seconds_count", {{"method", "Localize"}}).empty());
}

// The names the Prometheus rules use and the table of server/README.md are the exported ones: a
// renamed metric must be renamed there too.
TEST_F(ServiceTest, MetricsNamedInTheRulesAndTheReadmeAreExported) {
  ASSERT_TRUE(client_->Align("site", **submap_).ok());
  const scrape::Scrape metrics = ScrapeMetrics();
  std::set<std::string> exported;
  for (const auto& [name, type] : metrics.types) {
    if (name.rfind("mapalign_", 0) == 0) exported.insert(name);
  }
  EXPECT_GE(exported.size(), 15u);
  auto read = [](const std::string& relative) {
    std::ifstream f(std::string(test_paths::kSourceDir) + "/" + relative);
    EXPECT_TRUE(f.good()) << relative;
    return std::string(std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>());
  };
  // Every metric a rule reads (a histogram by its _bucket, _sum or _count series).
  const std::string rules = read("deploy/prometheus/rules.yml");
  const std::regex name(R"(\bmapalign_[a-z_]+)");
  int used = 0;
  for (std::sregex_iterator it(rules.begin(), rules.end(), name), end; it != end; ++it) {
    std::string n = it->str();
    for (const char* suffix : {"_bucket", "_sum", "_count"}) {
      const std::string sfx = suffix;
      if (n.size() > sfx.size() && n.compare(n.size() - sfx.size(), sfx.size(), sfx) == 0 &&
          exported.count(n.substr(0, n.size() - sfx.size())) > 0) {
        n = n.substr(0, n.size() - sfx.size());
      }
    }
    EXPECT_TRUE(exported.count(n) > 0) << "rules.yml uses " << it->str();
    ++used;
  }
  EXPECT_GT(used, 5);
  // The README's table: one row per exported metric, no row for another.
  const std::string readme = read("server/README.md");
  const std::regex row(R"(\n\| `(mapalign_[a-z_]+)` \|)");
  std::set<std::string> documented;
  for (std::sregex_iterator it(readme.begin(), readme.end(), row), end; it != end; ++it) {
    documented.insert((*it)[1]);
  }
  EXPECT_EQ(documented, exported);
}

}  // namespace
}  // namespace mapalign
