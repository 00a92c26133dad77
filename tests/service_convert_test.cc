// The conversion module (points <-> bytes, checksum, poses, results, statuses), the worker pool's
// bound, and the server's flag parser: the pieces under the service, without a network.
#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <condition_variable>
#include <mutex>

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
  for (int k = 0; k < 36; ++k) h.covariance(k / 6, k % 6) = 0.001 * (k + 1);
  h.has_covariance = true;
  r.hypotheses.push_back(h);
  Hypothesis d = h;
  d.from_grid = false;
  d.has_covariance = false;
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

}  // namespace
}  // namespace mapalign
