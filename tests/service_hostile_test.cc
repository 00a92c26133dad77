// Hostile input against an in-process server: every bad stream, limit and stall gets a clear
// status, and the server keeps serving afterwards (no crash, no stuck worker or slot).
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>
#include <spdlog/spdlog.h>

#include <array>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <thread>

#include "client/robot_client.h"
#include "core/cloud/io.h"
#include "core/eval/metrics.h"
#include "core/sim/scene.h"
#include "proto/convert.h"
#include "server/server.h"

namespace mapalign {
namespace {

using std::chrono::milliseconds;

Cloud Points(std::initializer_list<std::array<float, 3>> pts) {
  Cloud c;
  for (const auto& p : pts) c.push_back(PointT(p[0], p[1], p[2]));
  return c;
}

// A small cloud with area (a 10 x 10 grid over 5 m, slightly bumpy).
Cloud Grid() {
  Cloud c;
  for (int i = 0; i < 10; ++i) {
    for (int j = 0; j < 10; ++j) {
      c.push_back(PointT(0.5f * i, 0.5f * j, 0.05f * static_cast<float>((i * j) % 3)));
    }
  }
  return c;
}

class HostileTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    spdlog::set_level(spdlog::level::err);
    dir_ =
        new std::string(::testing::TempDir() + "/mapalign_hostile_" + std::to_string(::getpid()));
    std::filesystem::create_directories(*dir_ + "/root");
    SceneParams p;
    p.extent = 20.0;
    p.objects = 25;
    p.layout_seed = 5;
    auto map = MakeStructuredScene(p);
    ASSERT_TRUE(map.ok());
    map_ = new CloudPtr(*map);
    // The good sub-map of ExpectStillServing: what a robot sees within 8 m, sampled apart from the
    // map, under a rigid motion.
    p.noise_seed = 9;
    p.spacing = 0.12;
    p.crop_centre = Eigen::Vector2d(3.0, -2.0);
    p.crop_radius = 8.0;
    auto sub = MakeStructuredScene(p);
    ASSERT_TRUE(sub.ok());
    truth_ = new Eigen::Isometry3d(RandomTransform(31, 5.0).inverse());
    good_ = new CloudPtr(TransformCloud(**sub, truth_->inverse()));

    server::ServerOptions o;
    o.listen = "127.0.0.1:0";
    o.insecure = true;
    o.workers = 1;
    o.max_queue = 2;
    o.max_points = 50000;
    o.max_map_points = 200000;
    o.max_message_bytes = 256 * 1024;
    o.max_chunks = 40;
    o.idle_timeout_s = 0.6;
    o.max_stream_s = 2.0;
    o.max_session_s = 30.0;
    o.max_streams = 3;
    o.max_sessions = 1;
    o.max_map_file_bytes = 4 << 20;
    o.map_root = *dir_ + "/root";
    auto s = server::Server::Start(o);
    ASSERT_TRUE(s.ok()) << s.status();
    server_ = s->release();
    client_ = client::RobotClient::Connect(Target()).release();
    auto up = client_->UploadMap("site", **map_);
    ASSERT_TRUE(up.ok()) << up.status();
    auto settled = server_->maps().WaitSettled("site");
    ASSERT_TRUE(settled.ok());
    ASSERT_EQ(settled->state, server::MapState::kReady) << settled->error;
  }
  static void TearDownTestSuite() {
    delete client_;
    delete server_;
    std::filesystem::remove_all(*dir_);
    delete dir_;
    delete map_;
    delete good_;
    delete truth_;
  }

  static std::string Target() { return "127.0.0.1:" + std::to_string(server_->port()); }

  static v1::AlignRequest Header(const v1::CloudHeader& cloud, const std::string& map = "site") {
    v1::AlignRequest r;
    r.mutable_header()->set_map_id(map);
    *r.mutable_header()->mutable_cloud() = cloud;
    return r;
  }
  static v1::AlignRequest Chunk(std::string bytes) {
    v1::AlignRequest r;
    r.mutable_chunk()->set_points(std::move(bytes));
    return r;
  }
  static std::string Bytes(const Cloud& c) {
    std::string b;
    wire::AppendPointBytes(c, 0, c.size(), &b);
    return b;
  }
  // Header and one chunk of all of `c`.
  static std::vector<v1::AlignRequest> Stream(const Cloud& c) {
    return {Header(wire::MakeCloudHeader(c)), Chunk(Bytes(c))};
  }

  // Sends `msgs` (pausing `pause` after them, then half-closing unless `half_close` is false) and
  // returns the server's status; bounded by a 20 s deadline.
  static grpc::Status RawAlign(const std::vector<v1::AlignRequest>& msgs,
                               milliseconds pause = milliseconds(0), bool half_close = true) {
    grpc::ClientContext ctx;
    ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(20));
    v1::AlignResponse resp;
    auto w = client_->alignment_stub().Align(&ctx, &resp);
    for (const auto& m : msgs) {
      if (!w->Write(m)) break;
    }
    if (pause.count() > 0) std::this_thread::sleep_for(pause);
    if (half_close) w->WritesDone();
    return w->Finish();
  }

  static grpc::Status RawUpload(const std::string& id, const Cloud& c) {
    grpc::ClientContext ctx;
    ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(20));
    v1::MapInfo info;
    auto w = client_->map_stub().UploadMap(&ctx, &info);
    v1::UploadMapRequest h;
    h.mutable_header()->set_map_id(id);
    *h.mutable_header()->mutable_cloud() = wire::MakeCloudHeader(c);
    if (w->Write(h)) {
      wire::ForEachChunk(c, 1000, [&](std::string&& b) {
        v1::UploadMapRequest r;
        r.mutable_chunk()->set_points(std::move(b));
        return w->Write(r);
      });
    }
    w->WritesDone();
    return w->Finish();
  }

  // The server still aligns a good sub-map right (nothing stuck, every slot released).
  static void ExpectStillServing() {
    auto r = client_->Align("site", **good_);
    ASSERT_TRUE(r.ok()) << r.status();
    ASSERT_FALSE(r->hypotheses.empty());
    const PoseError e = ComputePoseError(r->hypotheses[0].T_map_submap, *truth_);
    EXPECT_LT(e.translation, 0.05);
    EXPECT_LT(e.rotation, 0.5 * M_PI / 180.0);
  }

  // Polls `done` every 5 ms until it holds; false after 60 s (a bound on a hang, not a timing).
  static bool WaitFor(const std::function<bool()>& done) {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
    while (!done()) {
      if (std::chrono::steady_clock::now() > deadline) return false;
      std::this_thread::sleep_for(milliseconds(5));
    }
    return true;
  }

  static std::string* dir_;
  static CloudPtr* map_;
  static CloudPtr* good_;
  static Eigen::Isometry3d* truth_;
  static server::Server* server_;
  static client::RobotClient* client_;
};

std::string* HostileTest::dir_ = nullptr;
CloudPtr* HostileTest::map_ = nullptr;
CloudPtr* HostileTest::good_ = nullptr;
Eigen::Isometry3d* HostileTest::truth_ = nullptr;
server::Server* HostileTest::server_ = nullptr;
client::RobotClient* HostileTest::client_ = nullptr;

TEST_F(HostileTest, CountsChecksumsAndTruncation) {
  const Cloud g = Grid();
  const std::string all = Bytes(g);
  v1::CloudHeader h = wire::MakeCloudHeader(g);
  // Fewer points than announced (the stream ends early).
  EXPECT_EQ(RawAlign({Header(h), Chunk(all.substr(0, 12 * 40))}).error_code(),
            grpc::StatusCode::INVALID_ARGUMENT);
  // Header only, then the end.
  EXPECT_EQ(RawAlign({Header(h)}).error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  // More than announced.
  v1::CloudHeader fewer = h;
  fewer.set_point_count(10);
  EXPECT_EQ(RawAlign({Header(fewer), Chunk(all)}).error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  // A partial point.
  EXPECT_EQ(RawAlign({Header(h), Chunk(all.substr(0, 13))}).error_code(),
            grpc::StatusCode::INVALID_ARGUMENT);
  // A flipped byte: the checksum says so.
  std::string flipped = all;
  flipped[100] ^= 0x20;
  const grpc::Status s = RawAlign({Header(h), Chunk(flipped)});
  EXPECT_EQ(s.error_code(), grpc::StatusCode::DATA_LOSS) << s.error_message();
  // A count near 2^64 is refused at the header, before anything is allocated.
  v1::CloudHeader huge = h;
  huge.set_point_count(std::numeric_limits<std::uint64_t>::max());
  EXPECT_EQ(RawAlign({Header(huge)}).error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
  // A client that cancels mid-stream leaves nothing behind.
  {
    grpc::ClientContext ctx;
    v1::AlignResponse resp;
    auto w = client_->alignment_stub().Align(&ctx, &resp);
    w->Write(Header(h));
    w->Write(Chunk(all.substr(0, 120)));
    ctx.TryCancel();
    EXPECT_EQ(w->Finish().error_code(), grpc::StatusCode::CANCELLED);
  }
  ExpectStillServing();
}

TEST_F(HostileTest, NonFiniteAbsurdAndDegenerateClouds) {
  const float nan = std::numeric_limits<float>::quiet_NaN();
  const float inf = std::numeric_limits<float>::infinity();
  EXPECT_EQ(RawAlign(Stream(Points({{nan, 0, 0}, {inf, 1, 1}, {0, -inf, 2}}))).error_code(),
            grpc::StatusCode::INVALID_ARGUMENT);
  Cloud far = Grid();
  far.push_back(PointT(2.0e6f, 0, 0));  // |x| > 1e6 m after the client's recentring
  const grpc::Status f = RawAlign(Stream(far));
  EXPECT_EQ(f.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(f.error_message().find("exceeds"), std::string::npos) << f.error_message();
  Cloud same, line;
  for (int i = 0; i < 500; ++i) {
    same.push_back(PointT(1, 2, 3));
    line.push_back(PointT(0.1f * i, 0.2f * i, -0.05f * i));
  }
  for (const Cloud* c : {&same, &line}) {
    const grpc::Status d = RawAlign(Stream(*c));
    EXPECT_EQ(d.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
    EXPECT_NE(d.error_message().find("no area"), std::string::npos) << d.error_message();
    EXPECT_EQ(RawUpload("degenerate", *c).error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  }
  EXPECT_EQ(RawUpload("far", far).error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_EQ(client_->GetMapInfo("far").status().code(), absl::StatusCode::kNotFound);
  // A cloud with some NaN among good points is fine: they are dropped.
  Cloud mixed = Grid();
  mixed.push_back(PointT(nan, nan, nan));
  const grpc::Status m = RawAlign(Stream(mixed));
  EXPECT_TRUE(m.ok() || m.error_code() == grpc::StatusCode::INVALID_ARGUMENT) << m.error_message();
  EXPECT_EQ(m.error_message().find("no finite"), std::string::npos) << m.error_message();
  ExpectStillServing();
}

TEST_F(HostileTest, SizeLimits) {
  Cloud big;
  for (int i = 0; i < 60000; ++i) big.push_back(PointT(0.01f * (i % 300), 0.01f * (i / 300), 0));
  // More points than --max-points: refused at the header.
  EXPECT_EQ(RawAlign({Header(wire::MakeCloudHeader(big))}).error_code(),
            grpc::StatusCode::RESOURCE_EXHAUSTED);
  // One message above the receive limit (256 KiB here).
  Cloud half;
  half.insert(half.end(), big.begin(), big.begin() + 40000);
  EXPECT_EQ(RawAlign(Stream(half)).error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
  // Too many chunks (empty chunks count).
  std::vector<v1::AlignRequest> many = {Header(wire::MakeCloudHeader(Grid()))};
  for (int i = 0; i < 50; ++i) many.push_back(Chunk(""));
  const grpc::Status c = RawAlign(many);
  EXPECT_EQ(c.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED) << c.error_message();
  // An uploaded map above --max-map-points.
  Cloud huge_map;
  for (int i = 0; i < 200001; ++i) {
    huge_map.push_back(PointT(0.01f * (i % 1000), 0.01f * (i / 1000), 0));
  }
  EXPECT_EQ(RawUpload("huge", huge_map).error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
  ExpectStillServing();
}

TEST_F(HostileTest, IdleAndOverlongStreamsEnd) {
  const Cloud g = Grid();
  const v1::CloudHeader h = wire::MakeCloudHeader(g);
  // Nothing at all after opening, header then silence, and silence without a half-close.
  EXPECT_EQ(RawAlign({}, milliseconds(1500), false).error_code(),
            grpc::StatusCode::DEADLINE_EXCEEDED);
  const grpc::Status idle = RawAlign({Header(h)}, milliseconds(1500), false);
  EXPECT_EQ(idle.error_code(), grpc::StatusCode::DEADLINE_EXCEEDED);
  EXPECT_NE(idle.error_message().find("idle"), std::string::npos) << idle.error_message();
  // Trickling empty chunks keeps the stream from being idle, but not past --max-stream-seconds.
  {
    grpc::ClientContext ctx;
    v1::AlignResponse resp;
    auto w = client_->alignment_stub().Align(&ctx, &resp);
    v1::CloudHeader one = wire::MakeCloudHeader(Points({{0, 0, 0}}));
    w->Write(Header(one));
    for (int i = 0; i < 35 && w->Write(Chunk("")); ++i) {
      std::this_thread::sleep_for(milliseconds(100));
    }
    const grpc::Status s = w->Finish();
    EXPECT_EQ(s.error_code(), grpc::StatusCode::DEADLINE_EXCEEDED) << s.error_message();
    EXPECT_NE(s.error_message().find("open longer"), std::string::npos) << s.error_message();
  }
  // An idle upload ends too.
  {
    grpc::ClientContext ctx;
    v1::MapInfo info;
    auto w = client_->map_stub().UploadMap(&ctx, &info);
    // Finish waits for the server's status: the idle timeout is what ends the call.
    EXPECT_EQ(w->Finish().error_code(), grpc::StatusCode::DEADLINE_EXCEEDED);
  }
  ExpectStillServing();
}

TEST_F(HostileTest, StreamAndSessionCaps) {
  // --max-streams 3: three silent streams hold every slot; a fourth is refused at once.
  std::vector<std::unique_ptr<grpc::ClientContext>> ctxs;
  std::vector<v1::AlignResponse> resps(4);
  std::vector<std::unique_ptr<grpc::ClientWriter<v1::AlignRequest>>> ws;
  const v1::CloudHeader h = wire::MakeCloudHeader(Grid());
  for (int i = 0; i < 3; ++i) {
    ctxs.push_back(std::make_unique<grpc::ClientContext>());
    ws.push_back(client_->alignment_stub().Align(ctxs.back().get(), &resps[i]));
    ASSERT_TRUE(ws.back()->Write(Header(h)));
  }
  ASSERT_TRUE(WaitFor([] { return server_->streams_in_use() == 3; }));
  const grpc::Status refused = RawAlign(Stream(Grid()));
  EXPECT_EQ(refused.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED) << refused.error_message();
  // The idle timeout frees them.
  for (auto& w : ws) EXPECT_EQ(w->Finish().error_code(), grpc::StatusCode::DEADLINE_EXCEEDED);

  // --max-sessions 1: a second Localize session is refused while the first is open.
  grpc::ClientContext c1, c2;
  auto s1 = client_->alignment_stub().Localize(&c1);
  v1::LocalizeRequest start;
  start.mutable_start()->set_map_id("site");
  ASSERT_TRUE(s1->Write(start));
  ASSERT_TRUE(WaitFor([] { return server_->sessions_in_use() == 1; }));
  auto s2 = client_->alignment_stub().Localize(&c2);
  s2->Write(start);
  s2->WritesDone();
  EXPECT_EQ(s2->Finish().error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
  // The first one, left idle, ends with DEADLINE_EXCEEDED (and frees the slot).
  v1::LocalizeResponse r;
  while (s1->Read(&r)) {
  }
  const grpc::Status s = s1->Finish();
  EXPECT_EQ(s.error_code(), grpc::StatusCode::DEADLINE_EXCEEDED) << s.error_message();
  ExpectStillServing();
}

TEST_F(HostileTest, LoadMapFilesAreChecked) {
  const std::string root = *dir_ + "/root";
  // Outside the map root (directly, and through '..').
  const std::string outside = *dir_ + "/outside.pcd";
  ASSERT_TRUE(SavePcd(outside, Grid()).ok());
  EXPECT_EQ(client_->LoadMap("o1", outside).status().code(), absl::StatusCode::kPermissionDenied);
  EXPECT_EQ(client_->LoadMap("o2", root + "/../outside.pcd").status().code(),
            absl::StatusCode::kPermissionDenied);
  // Larger than --max-map-file-bytes.
  {
    std::ofstream f(root + "/big.pcd", std::ios::binary);
    f << std::string(5 << 20, 'x');
  }
  EXPECT_EQ(client_->LoadMap("big", root + "/big.pcd").status().code(),
            absl::StatusCode::kResourceExhausted);
  // Accepted, then FAILED with the reason: truncated, absurd, degenerate.
  {
    std::ofstream f(root + "/truncated.pcd", std::ios::binary);
    f << "VERSION .7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 1000\nHEIGHT 1\n"
         "POINTS 1000\nDATA binary\n"
      << std::string(100, '\0');
  }
  Cloud far = Grid();
  for (auto& p : far) p.x *= 5e5f;  // spread over 2e6 m: beyond the limit even after recentring
  ASSERT_TRUE(SavePcd(root + "/far.pcd", far).ok());
  Cloud line;
  for (int i = 0; i < 300; ++i) line.push_back(PointT(0.1f * i, 0, 0));
  ASSERT_TRUE(SavePcd(root + "/line.pcd", line).ok());
  for (const std::string name : {"truncated", "far", "line"}) {
    const std::string id = "file-" + name;
    ASSERT_TRUE(client_->LoadMap(id, root + "/" + name + ".pcd").ok()) << id;
    auto m = server_->maps().WaitSettled(id);
    ASSERT_TRUE(m.ok());
    EXPECT_EQ(m->state, server::MapState::kFailed) << id;
    EXPECT_FALSE(m->error.empty()) << id;
  }
  ExpectStillServing();
}

}  // namespace
}  // namespace mapalign
