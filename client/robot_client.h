// RobotClient: the C++ API a robot (or any tool) uses to talk to mapalign-server.
#pragma once

#include <grpcpp/channel.h>

#include <Eigen/Core>
#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "core/cloud/io.h"
#include "core/pipeline/aligner.h"
#include "grpc/health/v1/health.grpc.pb.h"
#include "mapalign/v1/mapalign.grpc.pb.h"

namespace mapalign::client {

struct RobotClientOptions {
  std::chrono::milliseconds timeout{120000};  ///< deadline of each call
  std::size_t chunk_points = 0;               ///< points per chunk; 0: ~64 KiB chunks
};

/// Per-request alignment options (empty / unset: the server's and the map's).
struct AlignCall {
  std::string preset;                    ///< must match the map's feature parameters if given
  double voxel_size = 0.0;               ///< [m]; 0: the map's
  int max_hypotheses = 0;                ///< 0: the preset's
  std::optional<double> min_confidence;  ///< [0,1]
  std::optional<std::uint64_t> seed;     ///< unset: 42 (as the offline tool)
  std::string request_id;                ///< empty: the server makes one
  std::chrono::milliseconds timeout{0};  ///< 0: the client's
};

struct AlignReply {
  AlignResult result;  ///< hypotheses T_map_submap in the map file's frame
  std::string preset;
  std::string map_id;
  std::string request_id;
  double queue_ms = 0.0;    ///< waited on the server for a worker
  double receive_ms = 0.0;  ///< the server received the points in
  double round_trip_ms = 0.0;
};

/// One scan of a Localize session: points in the scan frame and the odometry pose.
struct LocalizeScan {
  std::uint64_t seq = 0;  ///< increasing
  double stamp = 0.0;     ///< [s]
  Eigen::Isometry3d T_odom_scan = Eigen::Isometry3d::Identity();
  CloudConstPtr cloud;
};

/// What the server answered after aligning the sub-map accumulated up to scan `seq`.
struct LocalizeUpdate {
  std::uint64_t seq = 0;
  std::vector<Hypothesis> hypotheses;  ///< T_map_submap here is T_map_odom (map file's frame)
  StageTimings timings_ms;
  std::size_t submap_points = 0;
  std::size_t scans = 0;
};

struct LocalizeCall {
  AlignCall align;                    ///< timeout 0: no deadline for the session
  std::size_t max_submap_points = 0;  ///< 0: the server's default
  std::string session_id;
};

class RobotClient {
 public:
  explicit RobotClient(std::shared_ptr<grpc::Channel> channel, RobotClientOptions options = {});
  /// An insecure channel to HOST:PORT.
  static std::unique_ptr<RobotClient> Connect(const std::string& target,
                                              RobotClientOptions options = {});

  absl::StatusOr<std::vector<v1::MapInfo>> ListMaps();
  absl::StatusOr<v1::MapInfo> GetMapInfo(const std::string& map_id);
  /// Asks the server to load one of its files as `map_id` (returns while LOADING).
  absl::StatusOr<v1::MapInfo> LoadMap(const std::string& map_id, const std::string& server_path);
  /// Streams `map` to the server as `map_id` (returns while LOADING).
  absl::StatusOr<v1::MapInfo> UploadMap(const std::string& map_id, const Cloud& map);
  /// Polls GetMapInfo until the map leaves LOADING or `timeout` passes (DEADLINE_EXCEEDED).
  absl::StatusOr<v1::MapInfo> WaitForMap(const std::string& map_id,
                                         std::chrono::milliseconds timeout);

  /// Registers `submap` (sub-map frame) into map `map_id`. Errors: the server's status (see the
  /// proto), UNAVAILABLE when it cannot be reached.
  absl::StatusOr<AlignReply> Align(const std::string& map_id, const Cloud& submap,
                                   const AlignCall& call = {});
  /// Reads `path` (LoadCloud: far coordinates recentred) and aligns it; poses are returned in the
  /// file's own frame. Errors of LoadCloud come back unchanged.
  absl::StatusOr<AlignReply> AlignFile(const std::string& map_id, const std::string& path,
                                       const AlignCall& call = {}, const LoadOptions& load = {});

  /// Runs a Localize session: sends the scans `next_scan` yields (nullopt: the end) from a writer
  /// thread and calls `on_update` for each answer as it arrives. Returns the session's status.
  absl::Status Localize(const std::string& map_id,
                        const std::function<std::optional<LocalizeScan>()>& next_scan,
                        const std::function<void(const LocalizeUpdate&)>& on_update,
                        const LocalizeCall& call = {});

  /// grpc.health.v1 Check of `service` ("" = the whole server): true when SERVING.
  absl::StatusOr<bool> IsServing(const std::string& service = "");
  /// Waits (bounded by `timeout`) until health says SERVING.
  absl::Status WaitForServing(std::chrono::milliseconds timeout);

  v1::AlignmentService::Stub& alignment_stub() { return *alignment_; }
  v1::MapService::Stub& map_stub() { return *maps_; }

 private:
  void SetDeadline(grpc::ClientContext* ctx, std::chrono::milliseconds timeout) const;
  RobotClientOptions options_;
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<v1::MapService::Stub> maps_;
  std::unique_ptr<v1::AlignmentService::Stub> alignment_;
  std::unique_ptr<grpc::health::v1::Health::Stub> health_;
};

}  // namespace mapalign::client
