// The conversion module (points <-> bytes, checksum, poses, results, statuses), the worker pool's
// bound, and the server's flag parser: the pieces under the service, without a network.
#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <condition_variable>
#include <map>
#include <mutex>
#include <set>
#include <string>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "absl/strings/strip.h"
#include "core/sim/scene.h"
#include "proto/convert.h"
#include "server/options.h"
#include "server/worker_pool.h"

namespace mapalign {
namespace {

Cloud SmallCloud(std::size_t n) {
  Cloud c;
  for (std::size_t i = 0; i < n; ++i) {
    c.push_back(PointT(0.5f * i, -1.25f * i, 3.0f + 0.001f * i));
  }
  return c;
}

TEST(ConvertTest, PointsSurviveChunkingAndChecksum) {
  const Cloud c = SmallCloud(10000);
  const v1::CloudHeader h = wire::MakeCloudHeader(c);
  EXPECT_EQ(h.point_count(), 10000u);
  auto r = wire::PointStreamReceiver::Start(h, 1000000);
  ASSERT_TRUE(r.ok()) << r.status();
  int chunks = 0;
  wire::ForEachChunk(c, 777, [&](std::string&& bytes) {
    EXPECT_LE(bytes.size(), 777 * wire::kBytesPerPoint);
    ++chunks;
    return r->Add(bytes).ok();
  });
  EXPECT_EQ(chunks, 13);
  auto out = r->Finish();
  ASSERT_TRUE(out.ok()) << out.status();
  ASSERT_EQ((*out)->size(), c.size());
  for (std::size_t i = 0; i < c.size(); ++i) {
    EXPECT_EQ((**out)[i].x, c[i].x);
    EXPECT_EQ((**out)[i].z, c[i].z);
  }
}

// The same points in three layouts (PCL's padded PointXYZ, packed Eigen vectors, a raw buffer of
// 5 floats a point) give the same wire bytes and checksum: the robot side needs no PCL.
TEST(ConvertTest, AnyPointLayoutEncodesTheSameBytes) {
  const Cloud c = SmallCloud(3000);
  const std::vector<Eigen::Vector3f> packed = ToPoints(c);
  std::vector<float> strided;
  for (const PointT& p : c) strided.insert(strided.end(), {p.x, p.y, p.z, 7.0f, -7.0f});
  const PointsView views[] = {PointsView(c), PointsView(packed),
                              PointsView(strided.data(), c.size(), 5)};
  std::string expected;
  wire::AppendPointBytes(c, 0, c.size(), &expected);
  for (const PointsView& v : views) {
    ASSERT_EQ(v.size(), c.size());
    EXPECT_EQ(v[2999], c[2999].getVector3fMap());
    std::string bytes;
    wire::AppendPointBytes(v, 0, v.size(), &bytes);
    EXPECT_EQ(bytes, expected);
    EXPECT_EQ(wire::MakeCloudHeader(v).checksum_fnv1a64(),
              wire::MakeCloudHeader(c).checksum_fnv1a64());
  }
  // An empty view is a header of no points, and no chunk.
  EXPECT_EQ(wire::MakeCloudHeader(PointsView()).point_count(), 0u);
  int chunks = 0;
  EXPECT_TRUE(wire::ForEachChunk(std::vector<Eigen::Vector3f>(), 10, [&](std::string&&) {
    ++chunks;
    return true;
  }));
  EXPECT_EQ(chunks, 0);
}

TEST(ConvertTest, WireIsLittleEndianFloat32) {
  Cloud c;
  c.push_back(PointT(1.0f, -2.0f, 0.5f));
  std::string b;
  wire::AppendPointBytes(c, 0, 1, &b);
  ASSERT_EQ(b.size(), 12u);
  // 1.0f = 0x3f800000, little-endian: 00 00 80 3f.
  EXPECT_EQ(static_cast<unsigned char>(b[2]), 0x80);
  EXPECT_EQ(static_cast<unsigned char>(b[3]), 0x3f);
  // FNV-1a 64 of "a" (published test vector).
  EXPECT_EQ(wire::Fnv1a64("a"), 0xaf63dc4c8601ec8cULL);
}

TEST(ConvertTest, ReceiverRejectsBadStreams) {
  const Cloud c = SmallCloud(100);
  v1::CloudHeader h = wire::MakeCloudHeader(c);
  std::string all;
  wire::AppendPointBytes(c, 0, c.size(), &all);

  v1::CloudHeader empty;
  EXPECT_EQ(wire::PointStreamReceiver::Start(empty, 1000).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(wire::PointStreamReceiver::Start(h, 99).status().code(),
            absl::StatusCode::kResourceExhausted);

  auto partial = wire::PointStreamReceiver::Start(h, 1000);
  EXPECT_EQ(partial->Add(all.substr(0, 13)).code(), absl::StatusCode::kInvalidArgument);

  auto too_many = wire::PointStreamReceiver::Start(h, 1000);
  ASSERT_TRUE(too_many->Add(all).ok());
  EXPECT_EQ(too_many->Add(all.substr(0, 12)).code(), absl::StatusCode::kInvalidArgument);

  auto too_few = wire::PointStreamReceiver::Start(h, 1000);
  ASSERT_TRUE(too_few->Add(all.substr(0, 120)).ok());
  EXPECT_EQ(too_few->Finish().status().code(), absl::StatusCode::kInvalidArgument);

  v1::CloudHeader wrong_sum = h;
  wrong_sum.set_checksum_fnv1a64(h.checksum_fnv1a64() ^ 1);
  auto bad = wire::PointStreamReceiver::Start(wrong_sum, 1000);
  ASSERT_TRUE(bad->Add(all).ok());
  EXPECT_EQ(bad->Finish().status().code(), absl::StatusCode::kDataLoss);

  Cloud nans;
  for (int i = 0; i < 5; ++i) nans.push_back(PointT(NAN, 1, 2));
  auto nan_rx = wire::PointStreamReceiver::Start(wire::MakeCloudHeader(nans), 1000);
  std::string nb;
  wire::AppendPointBytes(nans, 0, nans.size(), &nb);
  ASSERT_TRUE(nan_rx->Add(nb).ok());
  const auto nan_out = nan_rx->Finish();
  EXPECT_EQ(nan_out.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(std::string(nan_out.status().message()).find("finite"), std::string::npos);
}

TEST(ConvertTest, NonFinitePointsAreDroppedAndCounted) {
  Cloud c = SmallCloud(10);
  c[3].y = std::numeric_limits<float>::infinity();
  auto r = wire::PointStreamReceiver::Start(wire::MakeCloudHeader(c), 100);
  std::string b;
  wire::AppendPointBytes(c, 0, c.size(), &b);
  ASSERT_TRUE(r->Add(b).ok());
  std::size_t dropped = 0;
  auto out = r->Finish(&dropped);
  ASSERT_TRUE(out.ok());
  EXPECT_EQ((*out)->size(), 9u);
  EXPECT_EQ(dropped, 1u);
}

TEST(ConvertTest, EstimatorByEnumOrByNameAndTheyMustAgree) {
  v1::AlignParams p;
  auto none = wire::EstimatorFromProto(p);
  ASSERT_TRUE(none.ok());
  EXPECT_FALSE(none->has_value());  // the preset's
  for (const EstimatorKind k :
       {EstimatorKind::kRansac, EstimatorKind::kFgr, EstimatorKind::kClique}) {
    v1::AlignParams by_enum;
    by_enum.set_estimator_kind(wire::EstimatorToProto(k));
    v1::AlignParams by_name;
    by_name.set_estimator(EstimatorKindName(k));
    v1::AlignParams both = by_enum;
    both.set_estimator(EstimatorKindName(k));
    for (const v1::AlignParams* q : {&by_enum, &by_name, &both}) {
      auto kind = wire::EstimatorFromProto(*q);
      ASSERT_TRUE(kind.ok()) << kind.status();
      ASSERT_TRUE(kind->has_value());
      EXPECT_EQ(**kind, k);
    }
  }
  v1::AlignParams conflict;
  conflict.set_estimator_kind(v1::ESTIMATOR_FGR);
  conflict.set_estimator("clique");
  EXPECT_EQ(wire::EstimatorFromProto(conflict).status().code(), absl::StatusCode::kInvalidArgument);
  v1::AlignParams unknown_name;
  unknown_name.set_estimator("teaser");
  EXPECT_EQ(wire::EstimatorFromProto(unknown_name).status().code(),
            absl::StatusCode::kInvalidArgument);
  v1::AlignParams unknown_enum;
  unknown_enum.set_estimator_kind(static_cast<v1::Estimator>(42));  // a newer client's value
  EXPECT_EQ(wire::EstimatorFromProto(unknown_enum).status().code(),
            absl::StatusCode::kInvalidArgument);
}

// The client's AlignRequestToProto and the server's AlignRequestFromProto are inverses, the prior
// moved by the map's offset on the way in; a request the server would refuse is refused there.
TEST(ConvertTest, AlignRequestRoundTripsWithTheMapOffset) {
  AlignRequest r;
  r.submap_gravity = Eigen::Vector3d(0.1, -0.2, -9.8);
  r.prior = PositionPrior{Eigen::Vector3d(500.0, 200.0, 30.0), 40.0};
  v1::AlignParams p;
  p.set_preset("default");
  wire::AlignRequestToProto(r, &p);
  EXPECT_EQ(p.preset(), "default");  // the rest of the params is left alone
  const Eigen::Vector3d offset(480.0, 190.0, 0.0);
  auto back = wire::AlignRequestFromProto(p, offset);
  ASSERT_TRUE(back.ok()) << back.status();
  ASSERT_TRUE(back->submap_gravity.has_value());
  EXPECT_EQ(*back->submap_gravity, *r.submap_gravity);
  ASSERT_TRUE(back->prior.has_value());
  EXPECT_EQ(back->prior->position, r.prior->position - offset);
  EXPECT_EQ(back->prior->radius, 40.0);

  v1::AlignParams empty;
  wire::AlignRequestToProto(AlignRequest{}, &empty);
  EXPECT_FALSE(empty.has_gravity());
  EXPECT_FALSE(empty.has_prior());

  AlignRequest bad;
  bad.prior = PositionPrior{Eigen::Vector3d::Zero(), -1.0};
  v1::AlignParams q;
  wire::AlignRequestToProto(bad, &q);
  EXPECT_EQ(wire::AlignRequestFromProto(q, Eigen::Vector3d::Zero()).status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(ConvertTest, GridModeFromTheWireAndUnknownValuesAreRefused) {
  v1::AlignParams p;
  auto none = wire::GridModeFromProto(p);
  ASSERT_TRUE(none.ok());
  EXPECT_FALSE(none->has_value());  // the preset's
  const std::pair<v1::GridMode, CrossViewMode> modes[] = {
      {v1::GRID_MODE_AUTO, CrossViewMode::kAuto},
      {v1::GRID_MODE_ONLY, CrossViewMode::kOnly},
      {v1::GRID_MODE_OFF, CrossViewMode::kOff}};
  for (const auto& [wire_mode, mode] : modes) {
    p.set_grid_mode(wire_mode);
    auto back = wire::GridModeFromProto(p);
    ASSERT_TRUE(back.ok()) << back.status();
    ASSERT_TRUE(back->has_value());
    EXPECT_EQ(**back, mode);
  }
  p.set_grid_mode(static_cast<v1::GridMode>(42));  // a newer client's value
  EXPECT_EQ(wire::GridModeFromProto(p).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(ConvertTest, PosesAndResultsRoundTrip) {
  AlignResult r;
  Hypothesis h;
  h.T_map_submap = RandomTransform(5, 20.0);
  h.confidence = 0.8;
  h.inliers = 42;
  h.fitness = 0.6;
  h.rmse = 0.05;
  h.from_grid = true;
  h.grid_score = 0.45;
  h.plane_fitness = 0.7;
  h.above_top = 0.05;
  h.above_top_support = 0.9;
  h.settled = true;
  for (int k = 0; k < 36; ++k) h.covariance(k / 6, k % 6) = 0.001 * (k + 1);
  h.has_covariance = true;
  r.hypotheses.push_back(h);
  Hypothesis d = h;
  d.from_grid = false;
  d.has_covariance = false;
  d.settled = false;
  r.hypotheses.push_back(d);
  r.timings_ms.matching = 12.5;
  r.timings_ms.total = 99.0;
  r.diagnostics.correspondences = 321;
  r.diagnostics.gravity_estimated = true;
  r.diagnostics.gravity_tilt = 0.1;
  r.diagnostics.grid_candidates = 48;
  r.diagnostics.grid_refined = 3;
  v1::AlignResponse p;
  wire::ResultToProto(r, &p);
  ASSERT_EQ(p.hypotheses(0).t_map_submap_size(), 16);
  // Row-major: element 3 is the x translation.
  EXPECT_DOUBLE_EQ(p.hypotheses(0).t_map_submap(3), h.T_map_submap.translation().x());
  auto back = wire::ResultFromProto(p);
  ASSERT_TRUE(back.ok()) << back.status();
  ASSERT_EQ(back->hypotheses.size(), 2u);
  EXPECT_TRUE(back->hypotheses[0].T_map_submap.isApprox(h.T_map_submap, 1e-12));
  EXPECT_EQ(back->hypotheses[0].inliers, 42);
  EXPECT_EQ(p.hypotheses(0).source(), v1::HYPOTHESIS_SOURCE_GRID);
  EXPECT_EQ(p.hypotheses(1).source(), v1::HYPOTHESIS_SOURCE_DESCRIPTORS);
  EXPECT_TRUE(back->hypotheses[0].from_grid);
  EXPECT_FALSE(back->hypotheses[1].from_grid);
  EXPECT_DOUBLE_EQ(back->hypotheses[0].grid_score, 0.45);
  EXPECT_DOUBLE_EQ(back->hypotheses[0].plane_fitness, 0.7);
  EXPECT_DOUBLE_EQ(back->hypotheses[0].above_top, 0.05);
  EXPECT_DOUBLE_EQ(back->hypotheses[0].above_top_support, 0.9);
  EXPECT_TRUE(back->hypotheses[0].settled);
  EXPECT_FALSE(back->hypotheses[1].settled);
  EXPECT_DOUBLE_EQ(back->timings_ms.matching, 12.5);
  EXPECT_EQ(back->diagnostics.correspondences, 321u);
  EXPECT_TRUE(back->diagnostics.gravity_estimated);
  EXPECT_NEAR(back->diagnostics.gravity_tilt, 0.1, 1e-12);
  EXPECT_EQ(back->diagnostics.grid_candidates, 48u);
  EXPECT_EQ(back->diagnostics.grid_refined, 3u);
  // The covariance: 36 numbers row-major, none without one; 35 or a NaN is refused.
  ASSERT_EQ(p.hypotheses(0).covariance_size(), 36);
  EXPECT_DOUBLE_EQ(p.hypotheses(0).covariance(7), 0.008);  // row 1, column 1
  EXPECT_EQ(p.hypotheses(1).covariance_size(), 0);
  EXPECT_TRUE(back->hypotheses[0].has_covariance);
  EXPECT_EQ(back->hypotheses[0].covariance, h.covariance);
  EXPECT_FALSE(back->hypotheses[1].has_covariance);
  {
    v1::AlignResponse bad = p;
    bad.mutable_hypotheses(0)->mutable_covariance()->RemoveLast();
    EXPECT_EQ(wire::ResultFromProto(bad).status().code(), absl::StatusCode::kInvalidArgument);
    bad = p;
    bad.mutable_hypotheses(0)->set_covariance(3, NAN);
    EXPECT_EQ(wire::ResultFromProto(bad).status().code(), absl::StatusCode::kInvalidArgument);
  }

  p.mutable_hypotheses(0)->mutable_t_map_submap()->RemoveLast();
  EXPECT_EQ(wire::ResultFromProto(p).status().code(), absl::StatusCode::kInvalidArgument);
  google::protobuf::RepeatedField<double> scaled;
  for (int i = 0; i < 16; ++i) scaled.Add(i % 5 == 0 ? 2.0 : 0.0);
  EXPECT_EQ(wire::PoseFromProto(scaled).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(ConvertTest, StatusCodesMapOneToOne) {
  for (absl::StatusCode code :
       {absl::StatusCode::kInvalidArgument, absl::StatusCode::kNotFound,
        absl::StatusCode::kFailedPrecondition, absl::StatusCode::kResourceExhausted,
        absl::StatusCode::kDeadlineExceeded, absl::StatusCode::kCancelled}) {
    const absl::Status s(code, "why");
    const grpc::Status g = wire::ToGrpcStatus(s);
    EXPECT_EQ(static_cast<int>(g.error_code()), static_cast<int>(code));
    EXPECT_EQ(g.error_message(), "why");
    const absl::Status back = wire::FromGrpcStatus(g);
    EXPECT_EQ(back.code(), code);
    EXPECT_EQ(back.message(), "why");
    // Made without a reason: the code's name, in the details.
    EXPECT_EQ(wire::ErrorReason(back), wire::DefaultReason(code));
    EXPECT_FALSE(wire::RetryDelay(back).has_value());
  }
  EXPECT_TRUE(wire::ToGrpcStatus(absl::OkStatus()).ok());
  EXPECT_TRUE(wire::ToGrpcStatus(absl::OkStatus()).error_details().empty());
  EXPECT_EQ(wire::DefaultReason(absl::StatusCode::kInvalidArgument), "INVALID_ARGUMENT");
  EXPECT_EQ(wire::DefaultReason(absl::StatusCode::kDataLoss), "DATA_LOSS");

  // Reason, metadata and retry delay survive the trip through the trailer.
  const absl::Status busy = wire::WithReason(
      wire::BusyError("busy", wire::reason::kQueueFull, std::chrono::milliseconds(1500)),
      wire::reason::kQueueFull, {{"workers", "2"}});
  const absl::Status back = wire::FromGrpcStatus(wire::ToGrpcStatus(busy));
  EXPECT_EQ(back.code(), absl::StatusCode::kResourceExhausted);
  EXPECT_EQ(wire::ErrorReason(back), "QUEUE_FULL");
  EXPECT_EQ(wire::ErrorMetadata(back).at("workers"), "2");
  EXPECT_EQ(wire::RetryDelay(back), std::chrono::milliseconds(1500));
  EXPECT_EQ(wire::DetailsText(back), "reason=QUEUE_FULL workers=2 retry_after_ms=1500");
  // Garbage in the trailer is ignored, not fatal.
  const absl::Status garbled = wire::FromGrpcStatus(
      grpc::Status(grpc::StatusCode::INTERNAL, "x", std::string("\xff\xff\x01", 3)));
  EXPECT_EQ(garbled.code(), absl::StatusCode::kInternal);
  EXPECT_EQ(wire::ErrorReason(garbled), "");
}

TEST(ConvertTest, StreamErrorsHaveReasons) {
  Cloud c;
  for (int i = 0; i < 10; ++i) c.push_back(PointT(i, i % 3, 0));
  v1::CloudHeader h = wire::MakeCloudHeader(c);
  auto too_many = wire::PointStreamReceiver::Start(h, 5);
  EXPECT_EQ(wire::ErrorReason(too_many.status()), "TOO_MANY_POINTS");
  EXPECT_EQ(wire::ErrorMetadata(too_many.status()).at("limit"), "5");
  h.set_checksum_fnv1a64(h.checksum_fnv1a64() ^ 1);
  auto r = wire::PointStreamReceiver::Start(h, 100);
  ASSERT_TRUE(r.ok());
  std::string bytes;
  wire::AppendPointBytes(c, 0, c.size(), &bytes);
  ASSERT_TRUE(r->Add(bytes).ok());
  auto bad = r->Finish();
  EXPECT_EQ(bad.status().code(), absl::StatusCode::kDataLoss);
  EXPECT_EQ(wire::ErrorReason(bad.status()), "BAD_CHECKSUM");
  auto r2 = wire::PointStreamReceiver::Start(wire::MakeCloudHeader(c), 100);
  ASSERT_TRUE(r2.ok());
  EXPECT_EQ(wire::ErrorReason(r2->Add("12345")), "MALFORMED_STREAM");
}

TEST(WorkerPoolTest, FullPoolRefusesAtOnceAndRunsWhatItAccepted) {
  std::mutex mu;
  std::condition_variable cv;
  bool release = false;
  int started = 0;
  std::atomic<int> done{0};
  {
    server::WorkerPool pool(1, 1);
    auto blocking = [&] {
      std::unique_lock<std::mutex> lock(mu);
      ++started;
      cv.notify_all();
      cv.wait(lock, [&] { return release; });
      ++done;
    };
    ASSERT_TRUE(pool.TrySubmit(blocking));
    {
      std::unique_lock<std::mutex> lock(mu);
      cv.wait(lock, [&] { return started == 1; });
    }
    EXPECT_TRUE(pool.TrySubmit([&] { ++done; }));   // the queue slot
    EXPECT_FALSE(pool.TrySubmit([&] { ++done; }));  // worker busy, queue full
    EXPECT_EQ(pool.queued(), 1u);
    EXPECT_EQ(pool.running(), 1u);
    {
      std::lock_guard<std::mutex> lock(mu);
      release = true;
    }
    cv.notify_all();
  }  // the destructor runs the queued job
  EXPECT_EQ(done.load(), 2);
}

TEST(ServerFlagsTest, ParsesEveryFlagAndRejectsBadOnes) {
  const char* argv[] = {
      "mapalign-server", "--listen", "127.0.0.1:0", "--map", "a=/x/a.pcd",   "--map=b=/y/b.ply",
      "--workers",       "3",        "--max-queue", "0",     "--voxel-size", "0.3",
      "--max-points",    "1000",     "--units",     "feet",  "--insecure"};
  bool help = false;
  auto o = server::ParseServerFlags(static_cast<int>(std::size(argv)), argv, &help);
  ASSERT_TRUE(o.ok()) << o.status();
  EXPECT_EQ(o->listen, "127.0.0.1:0");
  ASSERT_EQ(o->maps.size(), 2u);
  EXPECT_EQ(o->maps[1].id, "b");
  EXPECT_EQ(o->maps[1].path, "/y/b.ply");
  EXPECT_EQ(o->workers, 3);
  EXPECT_EQ(o->max_queue, 0);
  EXPECT_DOUBLE_EQ(o->voxel_size, 0.3);
  EXPECT_EQ(o->max_points, 1000u);
  EXPECT_EQ(o->units, LengthUnit::kFeet);
  EXPECT_TRUE(o->insecure);

  // Neither TLS with tokens nor --insecure; TLS halves; mTLS without TLS.
  for (std::vector<const char*> bad : {std::vector<const char*>{"s"},
                                       {"s", "--tls-cert", "c.pem", "--tls-key", "k.pem"},
                                       {"s", "--tokens", "t.txt"},
                                       {"s", "--tls-cert", "c.pem", "--tokens", "t.txt"},
                                       {"s", "--insecure", "--tls-client-ca", "ca.pem"}}) {
    EXPECT_EQ(
        server::ParseServerFlags(static_cast<int>(bad.size()), bad.data(), &help).status().code(),
        absl::StatusCode::kInvalidArgument)
        << bad.size();
  }
  const char* secure[] = {"s",      "--tls-cert",     "c.pem", "--tls-key",
                          "k.pem",  "--tokens",       "t.txt", "--tls-client-ca",
                          "ca.pem", "--idle-timeout", "2.5",   "--max-chunks",
                          "10"};
  auto so = server::ParseServerFlags(static_cast<int>(std::size(secure)), secure, &help);
  ASSERT_TRUE(so.ok()) << so.status();
  EXPECT_FALSE(so->insecure);
  EXPECT_EQ(so->tls_client_ca, "ca.pem");
  EXPECT_DOUBLE_EQ(so->idle_timeout_s, 2.5);
  EXPECT_EQ(so->max_chunks, 10u);

  for (std::vector<const char*> bad : {std::vector<const char*>{"s", "--workers", "0"},
                                       {"s", "--map", "noequals"},
                                       {"s", "--map", "a=1", "--map", "a=2"},
                                       {"s", "--listen", "nohost"},
                                       {"s", "--bogus", "1"},
                                       {"s", "--voxel-size"},
                                       {"s", "positional"}}) {
    EXPECT_EQ(
        server::ParseServerFlags(static_cast<int>(bad.size()), bad.data(), &help).status().code(),
        absl::StatusCode::kInvalidArgument)
        << bad[1];
  }
}

// The flags of a parse, as argv.
std::vector<const char*> Argv(const std::vector<std::string>& args) {
  std::vector<const char*> argv;
  for (const std::string& a : args) argv.push_back(a.c_str());
  return argv;
}

absl::StatusOr<server::ServerOptions> ParseArgs(const std::vector<std::string>& args, bool* help) {
  const std::vector<const char*> argv = Argv(args);
  return server::ParseServerFlags(static_cast<int>(argv.size()), argv.data(), help);
}

// Every flag that takes a value, each with one other than its default (--map and --fusion-owner
// twice: they are repeatable), and the switches.
const std::vector<std::pair<std::string, std::string>>& ValueFlags() {
  static const auto* flags = new std::vector<std::pair<std::string, std::string>>{
      {"--listen", "0.0.0.0:7000"},
      {"--health-listen", "0.0.0.0:7001"},
      {"--metrics", "127.0.0.1:9464"},
      {"--port-file", "/tmp/port"},
      {"--workers", "3"},
      {"--max-queue", "0"},
      {"--threads", "4"},
      {"--shutdown-grace", "7.5"},
      {"--log-level", "debug"},
      {"--map", "a=/x/a.pcd"},
      {"--map", "b=/y/b=c.ply"},
      {"--cache-dir", "/cache"},
      {"--preset", "shot"},
      {"--voxel-size", "0.3"},
      {"--descriptor-radius", "1.5"},
      {"--units", "ft"},
      {"--fusion-resolution", "0.5"},
      {"--fusion-min-confidence", "0.7"},
      {"--fusion-snapshot-interval", "0"},
      {"--fusion-maps", "a,b"},
      {"--fusion-owner", "c=10.0.0.7:50051"},
      {"--fusion-owner", "d=10.0.0.8:50051"},
      {"--tls-cert", "c.pem"},
      {"--tls-key", "k.pem"},
      {"--tls-client-ca", "ca.pem"},
      {"--tokens", "t.txt"},
      {"--map-root", "/maps"},
      {"--max-points", "1000"},
      {"--max-map-points", "2000"},
      {"--max-bytes", "8192"},
      {"--max-chunks", "10"},
      {"--max-stream-seconds", "20"},
      {"--max-session-seconds", "900"},
      {"--idle-timeout", "2.5"},
      {"--max-streams", "5"},
      {"--max-sessions", "6"},
      {"--max-uploads", "2"},
      {"--max-coordinate", "5000"},
      {"--max-map-file-bytes", "4096"},
      {"--busy-retry-delay", "0.25"},
      {"--keepalive-time-s", "20"},
      {"--keepalive-timeout-s", "5"},
      {"--keepalive-min-ping-interval-s", "10"},
      {"--keepalive-max-ping-strikes", "0"},
      {"--max-connection-age-s", "120"},
      {"--max-connection-age-grace-s", "60"}};
  return *flags;
}
const std::vector<std::string> kSwitches = {"--insecure", "--keep-serving-on-map-failure"};

TEST(ServerFlagsTest, EveryFlagRoundTripsInBothSpellings) {
  for (bool joined : {false, true}) {
    std::vector<std::string> args = {"mapalign-server"};
    for (const auto& [flag, value] : ValueFlags()) {
      if (joined) {
        args.push_back(flag + "=" + value);
      } else {
        args.push_back(flag);
        args.push_back(value);
      }
    }
    args.insert(args.end(), kSwitches.begin(), kSwitches.end());
    bool help = true;
    auto o = ParseArgs(args, &help);
    ASSERT_TRUE(o.ok()) << o.status();
    EXPECT_FALSE(help);
    EXPECT_EQ(o->listen, "0.0.0.0:7000");
    EXPECT_EQ(o->health_listen, "0.0.0.0:7001");
    EXPECT_EQ(o->metrics, "127.0.0.1:9464");
    EXPECT_EQ(o->port_file, "/tmp/port");
    EXPECT_EQ(o->workers, 3);
    EXPECT_EQ(o->max_queue, 0);
    EXPECT_EQ(o->threads, 4);
    EXPECT_EQ(o->shutdown_grace_s, 7.5);
    EXPECT_EQ(o->log_level, "debug");
    ASSERT_EQ(o->maps.size(), 2u);
    EXPECT_EQ(o->maps[0].id, "a");
    EXPECT_EQ(o->maps[0].path, "/x/a.pcd");
    EXPECT_EQ(o->maps[1].id, "b");
    EXPECT_EQ(o->maps[1].path, "/y/b=c.ply");
    EXPECT_TRUE(o->keep_serving_on_map_failure);
    EXPECT_EQ(o->cache_dir, "/cache");
    EXPECT_EQ(o->preset, "shot");
    EXPECT_EQ(o->voxel_size, 0.3);
    EXPECT_EQ(o->descriptor_radius, 1.5);
    EXPECT_EQ(o->units, LengthUnit::kFeet);
    EXPECT_EQ(o->fusion_resolution, 0.5);
    EXPECT_EQ(o->fusion_min_confidence, 0.7);
    EXPECT_EQ(o->fusion_snapshot_interval_s, 0.0);
    EXPECT_FALSE(o->fusion_all_maps);
    EXPECT_EQ(o->fusion_maps, (std::set<std::string>{"a", "b"}));
    EXPECT_EQ(o->fusion_owners, (std::map<std::string, std::string>{{"c", "10.0.0.7:50051"},
                                                                    {"d", "10.0.0.8:50051"}}));
    EXPECT_EQ(o->tls_cert, "c.pem");
    EXPECT_EQ(o->tls_key, "k.pem");
    EXPECT_EQ(o->tls_client_ca, "ca.pem");
    EXPECT_EQ(o->tokens_file, "t.txt");
    EXPECT_TRUE(o->insecure);
    EXPECT_EQ(o->map_root, "/maps");
    EXPECT_EQ(o->max_points, 1000u);
    EXPECT_EQ(o->max_map_points, 2000u);
    EXPECT_EQ(o->max_message_bytes, 8192);
    EXPECT_EQ(o->max_chunks, 10u);
    EXPECT_EQ(o->max_stream_s, 20.0);
    EXPECT_EQ(o->max_session_s, 900.0);
    EXPECT_EQ(o->idle_timeout_s, 2.5);
    EXPECT_EQ(o->max_streams, 5);
    EXPECT_EQ(o->max_sessions, 6);
    EXPECT_EQ(o->max_uploads, 2);
    EXPECT_EQ(o->max_abs_coordinate, 5000.0);
    EXPECT_EQ(o->max_map_file_bytes, 4096u);
    EXPECT_EQ(o->busy_retry_delay_s, 0.25);
    EXPECT_EQ(o->keepalive_time_s, 20.0);
    EXPECT_EQ(o->keepalive_timeout_s, 5.0);
    EXPECT_EQ(o->keepalive_min_ping_interval_s, 10.0);
    EXPECT_EQ(o->keepalive_max_ping_strikes, 0);
    EXPECT_EQ(o->max_connection_age_s, 120.0);
    EXPECT_EQ(o->max_connection_age_grace_s, 60.0);
  }
}

TEST(ServerFlagsTest, DefaultsAreTheOptionsStructs) {
  bool help = true;
  auto o = ParseArgs({"s", "--insecure"}, &help);
  ASSERT_TRUE(o.ok()) << o.status();
  EXPECT_FALSE(help);
  const server::ServerOptions d;
  EXPECT_EQ(o->listen, d.listen);
  EXPECT_TRUE(o->maps.empty());
  EXPECT_EQ(o->workers, d.workers);
  EXPECT_EQ(o->max_queue, d.max_queue);
  EXPECT_EQ(o->preset, d.preset);
  EXPECT_EQ(o->voxel_size, d.voxel_size);
  EXPECT_EQ(o->units, LengthUnit::kMetres);
  EXPECT_EQ(o->log_level, d.log_level);
  EXPECT_TRUE(o->fusion_all_maps);
  EXPECT_TRUE(o->fusion_maps.empty());
  EXPECT_TRUE(o->fusion_owners.empty());
  EXPECT_EQ(o->max_points, d.max_points);
  EXPECT_EQ(o->max_map_file_bytes, d.max_map_file_bytes);
  EXPECT_EQ(o->busy_retry_delay_s, d.busy_retry_delay_s);
  EXPECT_EQ(o->keepalive_max_ping_strikes, d.keepalive_max_ping_strikes);
  EXPECT_FALSE(o->keep_serving_on_map_failure);
  // The grace follows the longest call allowed unless given.
  EXPECT_EQ(o->max_connection_age_grace_s, std::max(d.max_session_s, d.max_stream_s));
  o = ParseArgs({"s", "--insecure", "--max-stream-seconds", "7200"}, &help);
  ASSERT_TRUE(o.ok()) << o.status();
  EXPECT_EQ(o->max_connection_age_grace_s, 7200.0);
}

TEST(ServerFlagsTest, RepeatsAndNumberSpellings) {
  bool help = false;
  // A flag given twice: the last counts; every occurrence is checked.
  auto o =
      ParseArgs({"s", "--insecure", "--workers", "3", "--workers=4", "--fusion-maps", "a",
                 "--fusion-maps", "none", "--fusion-owner", "a=h:1", "--fusion-owner", "a=h:2"},
                &help);
  ASSERT_TRUE(o.ok()) << o.status();
  EXPECT_EQ(o->workers, 4);
  EXPECT_FALSE(o->fusion_all_maps);
  EXPECT_TRUE(o->fusion_maps.empty());
  EXPECT_EQ(o->fusion_owners.at("a"), "h:2");
  EXPECT_FALSE(ParseArgs({"s", "--insecure", "--workers", "0", "--workers", "3"}, &help).ok());
  // Base 10 as before ("010" is ten, not octal eight); an empty --key= is an empty value.
  o = ParseArgs({"s", "--insecure", "--workers", "010", "--max-chunks", "+7", "--voxel-size", "0.1",
                 "--metrics", "127.0.0.1:1", "--metrics=", "--max-coordinate", "1e3"},
                &help);
  ASSERT_TRUE(o.ok()) << o.status();
  EXPECT_EQ(o->workers, 10);
  EXPECT_EQ(o->max_chunks, 7u);
  EXPECT_EQ(o->voxel_size, 0.1);
  EXPECT_EQ(o->metrics, "");
  EXPECT_EQ(o->max_abs_coordinate, 1000.0);
  o = ParseArgs({"s", "--insecure", "--insecure=true"}, &help);
  ASSERT_TRUE(o.ok()) << o.status();
  EXPECT_TRUE(o->insecure);
}

TEST(ServerFlagsTest, ErrorsAreInvalidArgumentAndNameTheFlag) {
  const std::vector<std::pair<std::vector<std::string>, std::string>> cases = {
      {{"s", "--insecure", "--bogus", "1"}, "unknown flag --bogus"},
      {{"s", "--insecure", "--bogus=1"}, "unknown flag --bogus"},
      {{"s", "--insecure", "-x"}, "unknown flag -x"},
      {{"s", "--insecure", "positional"}, "unexpected argument 'positional'"},
      {{"s", "--insecure", "--map", "a=1", "b=2"}, "unexpected argument 'b=2'"},
      {{"s", "--insecure", "--workers", "0"},
       "--workers: expected an integer in [1, 256], got '0'"},
      {{"s", "--insecure", "--workers", "2.5"}, "--workers: expected an integer"},
      {{"s", "--insecure", "--max-chunks", "0x10"}, "--max-chunks: expected an integer"},
      {{"s", "--insecure", "--max-bytes", "100"}, "--max-bytes: expected an integer in [4096"},
      {{"s", "--insecure", "--voxel-size"}, "--voxel-size"},
      {{"s", "--insecure", "--voxel-size", "nan"}, "--voxel-size: expected a non-negative number"},
      {{"s", "--insecure", "--voxel-size", "0"}, "--voxel-size: must be > 0"},
      {{"s", "--insecure", "--idle-timeout", "-1"},
       "--idle-timeout: expected a non-negative number, got '-1'"},
      {{"s", "--insecure", "--keepalive-timeout-s", "0"}, "--keepalive-timeout-s: must be > 0"},
      {{"s", "--insecure", "--shutdown-grace", "inf"}, "--shutdown-grace: expected a non-neg"},
      {{"s", "--insecure", "--map", "noequals"}, "--map: expected ID=PATH, got 'noequals'"},
      {{"s", "--insecure", "--map", "=x"}, "--map: expected ID=PATH"},
      {{"s", "--insecure", "--map", "a=1", "--map", "a=2"}, "--map: duplicate map id 'a'"},
      {{"s", "--insecure", "--fusion-owner", "a=nohostport"}, "--fusion-owner: expected ID="},
      {{"s", "--insecure", "--fusion-maps", "a,,b"}, "--fusion-maps: expected *, none or map ids"},
      {{"s", "--insecure", "--units", "yards"}, "--units: expected metres or feet, got 'yards'"},
      {{"s", "--insecure", "--log-level", "loud"}, "--log-level: unknown level 'loud'"},
      {{"s", "--insecure", "--fusion-resolution", "20"}, "--fusion-resolution: must be in [0.01"},
      {{"s", "--insecure", "--busy-retry-delay", "4000"}, "--busy-retry-delay: must be at most"},
      {{"s", "--insecure", "--listen", "nohost"}, "--listen: expected HOST:PORT, got 'nohost'"},
      {{"s", "--insecure", "--health-listen", "h:70000"}, "--health-listen: expected HOST:PORT"},
      {{"s", "--insecure", "--metrics", "nohost"}, "--metrics: expected HOST:PORT"},
      {{"s", "--insecure=false"}, "insecure"},
      {{"s", "--insecure", "--tls-cert", "c.pem"}, "--tls-cert and --tls-key go together"},
      {{"s"}, "refusing to start without TLS and tokens"},
  };
  for (const auto& [args, want] : cases) {
    bool help = true;
    const absl::Status s = ParseArgs(args, &help).status();
    EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument) << args.back() << ": " << s;
    EXPECT_NE(s.message().find(want), absl::string_view::npos) << want << "\n" << s;
    EXPECT_FALSE(help);
  }
}

TEST(ServerFlagsTest, HelpWinsAndListsEveryFlag) {
  for (const std::vector<std::string>& args :
       std::vector<std::vector<std::string>>{{"s", "--help"},
                                             {"s", "-h"},
                                             {"s", "--workers", "0", "--help"},
                                             {"s", "--bogus", "--help"},
                                             {"s", "--help", "--voxel-size"}}) {
    bool help = false;
    auto o = ParseArgs(args, &help);
    EXPECT_TRUE(o.ok()) << args[1] << ": " << o.status();
    EXPECT_TRUE(help) << args[1];
  }
  // --version is the parser's, as --help: only where it stands as a flag.
  for (const std::vector<std::string>& args : std::vector<std::vector<std::string>>{
           {"s", "--version"}, {"s", "--workers", "3", "--version"}}) {
    bool help = false, version = false;
    const std::vector<const char*> argv = Argv(args);
    auto o = server::ParseServerFlags(static_cast<int>(argv.size()), argv.data(), &help, &version);
    EXPECT_TRUE(o.ok()) << o.status();
    EXPECT_TRUE(version);
    EXPECT_FALSE(help);
  }
  {
    bool help = false, version = true;
    const std::vector<std::string> args = {"s", "--map", "a=/maps/--version", "--insecure"};
    const std::vector<const char*> argv = Argv(args);
    auto o = server::ParseServerFlags(static_cast<int>(argv.size()), argv.data(), &help, &version);
    ASSERT_TRUE(o.ok()) << o.status();
    EXPECT_FALSE(version) << "a value that reads --version is a value";
    ASSERT_EQ(o->maps.size(), 1u);
    EXPECT_EQ(o->maps[0].path, "/maps/--version");
  }
  // The help names exactly the flags the round trip covers (and --help, --version).
  const std::string usage = server::ServerUsage();
  std::set<std::string> listed;
  for (absl::string_view line : absl::StrSplit(usage, '\n')) {
    if (!absl::ConsumePrefix(&line, "  -")) continue;
    if (absl::ConsumePrefix(&line, "h,")) line.remove_prefix(1);
    listed.insert(absl::StrCat("-", line.substr(0, line.find(' '))));
  }
  std::set<std::string> want = {"--help", "--version"};
  for (const auto& [flag, value] : ValueFlags()) want.insert(flag);
  want.insert(kSwitches.begin(), kSwitches.end());
  EXPECT_EQ(listed, want) << usage;
  for (const char* part : {"Usage: mapalign-server", "Example:\n  mapalign-server ",
                           "Exit codes:", "=127.0.0.1:50051", "[1 - 256]=2", "=metres"}) {
    EXPECT_NE(usage.find(part), std::string::npos) << part << "\n" << usage;
  }
  // Descriptions are wrapped to the terminal's usual width.
  for (absl::string_view line : absl::StrSplit(usage, '\n')) {
    EXPECT_LE(line.size(), 100u) << line;
  }
}

}  // namespace
}  // namespace mapalign
