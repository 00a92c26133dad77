// RobotClient: the C++ API a robot (or any tool) uses to talk to mapalign-server. Library
// mapalign::client: the generated proto, proto/wire.h, net/ (TLS, tokens) and core/types (Eigen
// only); no server code and no point-cloud library (tests/link checks that). Reading point-cloud
// files is the caller's: points come in as a PointsView of any xyz layout.
#pragma once

#include <grpcpp/channel.h>
#include <grpcpp/support/channel_arguments.h>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "core/types/alignment.h"
#include "core/types/points.h"
#include "core/types/traversability.h"
#include "grpc/health/v1/health.grpc.pb.h"
#include "mapalign/v1/mapalign.grpc.pb.h"

namespace mapalign::client {

/// Recommended deadline of each RPC (the proto's comments): what RobotClient uses when neither
/// the call nor RobotClientOptions::timeout gives one. 0: none (long-lived streams; the server
/// bounds them with --max-session-seconds or the client cancels).
namespace recommended_deadline {
inline constexpr std::chrono::milliseconds kListMaps{10000};
inline constexpr std::chrono::milliseconds kGetMapInfo{10000};
inline constexpr std::chrono::milliseconds kLoadMap{30000};     ///< returns while LOADING
inline constexpr std::chrono::milliseconds kUploadMap{300000};  ///< = --max-stream-seconds
inline constexpr std::chrono::milliseconds kAlign{120000};      ///< receive + queue + pipeline
inline constexpr std::chrono::milliseconds kLocalize{0};        ///< a session: none
inline constexpr std::chrono::milliseconds kGetOctoMap{60000};
inline constexpr std::chrono::milliseconds kWatchOctoMap{0};  ///< until cancelled: none
inline constexpr std::chrono::milliseconds kGetTraversability{30000};
inline constexpr std::chrono::milliseconds kHealthCheck{5000};
}  // namespace recommended_deadline

/// Transport settings of the channels Connect and Create make (gRPC channel arguments).
struct ChannelOptions {
  /// Load-balancing policy: "round_robin" spreads calls over every address a `dns:///` target
  /// resolves to (replicas behind a headless Service, docs/deployment.md); empty: gRPC's
  /// default (pick_first: one connection).
  std::string lb_policy;
  /// Ping after this long without traffic, also on idle channels (NAT entries, radio links); at
  /// least the server's --keepalive-min-ping-interval-s (15 s) or it closes the connection. 0: no
  /// pings [ms].
  std::chrono::milliseconds keepalive_time{30000};
  std::chrono::milliseconds keepalive_timeout{10000};  ///< an unanswered ping closes it [ms]
  bool keepalive_without_calls = true;                 ///< ping channels with no call in flight too
  int max_receive_message_bytes = 0;  ///< largest message received [bytes]; 0: gRPC's 4 MiB
  int max_send_message_bytes = 0;     ///< largest message sent [bytes]; 0: gRPC's (no limit)
  /// The default service config retries the read-only calls (ListMaps, GetMapInfo, GetOctoMap
  /// before its first message, GetTraversability, health Check) on UNAVAILABLE (gRPC's own
  /// retries: 4 attempts, backoff 0.2 s x2 up to 2 s). false: no such retries.
  bool retry_unavailable = true;
};

/// RobotClient's own retries of "busy, retry later" refusals: RESOURCE_EXHAUSTED with a
/// google.rpc.RetryInfo (the server did nothing with the call), for every call. Each retry waits
/// the server's delay (cut to max_delay) plus up to 20% jitter.
struct RetryOptions {
  int max_attempts = 4;  ///< attempts of one call, the first included; 1: none
  std::chrono::milliseconds max_delay{10000};  ///< longest wait before a retry [ms]
  std::chrono::milliseconds max_total{30000};  ///< no retry starts later after the first [ms]
};

/// The service config ChannelOptions asks for (JSON): load-balancing policy and the methodConfig
/// with the UNAVAILABLE retryPolicy of the read-only calls.
std::string ServiceConfigJson(const ChannelOptions& options);
/// The gRPC channel arguments of `options` (keepalive, message sizes, load balancing, service
/// config).
grpc::ChannelArguments MakeChannelArguments(const ChannelOptions& options);

struct RobotClientOptions {
  /// Deadline of every call (a call's own timeout wins); 0: each RPC's recommended deadline
  /// (recommended_deadline) [ms].
  std::chrono::milliseconds timeout{0};
  std::size_t chunk_points = 0;  ///< points per chunk; 0: ~64 KiB chunks
  std::string token;       ///< bearer token sent as `authorization: Bearer <token>`; empty: none
  bool tls = false;        ///< TLS channel (Create); implied by any of the files below
  std::string ca;          ///< PEM CA the server's certificate must chain to; empty: system roots
  std::string cert;        ///< PEM client certificate (mutual TLS), with `key`
  std::string key;         ///< PEM client private key
  ChannelOptions channel;  ///< keepalive, message sizes, load balancing (Connect, Create)
  RetryOptions retry;      ///< retries of "busy, retry later" refusals
};

/// Per-request alignment options (empty / unset: the server's and the map's).
struct AlignCall {
  std::string preset;                    ///< must match the map's feature parameters if given
  double voxel_size = 0.0;               ///< [m]; 0: the map's
  int max_hypotheses = 0;                ///< 0: the preset's
  std::optional<double> min_confidence;  ///< [0,1]
  std::optional<std::uint64_t> seed;     ///< unset: 42 (as the offline tool)
  std::string estimator;                 ///< "", "ransac", "fgr" or "clique" ("": the preset's)
  /// The cross-view grid search: "", "auto", "only" (the grid alone, descriptor stages skipped)
  /// or "off" ("": the preset's). Another name is refused before sending (BAD_PARAMS).
  std::string grid_mode;
  std::optional<Eigen::Vector3d> gravity;  ///< sub-map (odometry) frame, from the IMU: 4-DoF
  std::optional<PositionPrior> prior;      ///< map file's frame [m]; restricts the map side
  std::string request_id;                  ///< empty: the server makes one
  std::chrono::milliseconds timeout{0};    ///< 0: the client's (recommended: 120 s)
};

/// The gravity and prior of `call` as a core request (what ValidateAlignRequest checks).
AlignRequest AlignRequestOf(const AlignCall& call);

/// The wire enum a grid-mode name ("auto", "only", "off", any case) stands for; none for another
/// name (and for "unspecified").
std::optional<v1::GridMode> GridModeByName(const std::string& name);

/// What the client checks of `call` before sending it: ValidateAlignRequest's checks and a known
/// grid_mode. Errors: INVALID_ARGUMENT with reason BAD_PARAMS.
absl::Status ValidateCall(const AlignCall& call);

struct AlignReply {
  /// Ranked distinct hypotheses T_map_submap (map file's frame; empty: no confident answer).
  std::vector<Hypothesis> hypotheses;
  StageTimings timings_ms;           ///< the server's pipeline time per stage
  v1::AlignDiagnostics diagnostics;  ///< what the pipeline saw (points, correspondences, ...)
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
  std::vector<Eigen::Vector3f> points;  ///< scan frame [m]
};

/// What the server answered after aligning the sub-map accumulated up to scan `seq`.
struct LocalizeUpdate {
  std::uint64_t seq = 0;
  std::vector<Hypothesis> hypotheses;  ///< T_map_submap here is T_map_odom (map file's frame)
  StageTimings timings_ms;
  std::size_t submap_points = 0;
  std::size_t scans = 0;
};

/// A GetOctoMap request (fused map; boxes in the fused map's frame: p_file = p + offset).
struct OctoMapCall {
  std::optional<Eigen::AlignedBox3d> bbox;     ///< unset: the whole map [m]
  std::optional<std::uint64_t> known_version;  ///< the client's copy: current -> no data sent
  std::uint64_t known_uid = 0;                 ///< with known_version: its map uid (0: any)
  std::uint32_t chunk_bytes = 0;               ///< 0: the server's (64 KiB)
  std::chrono::milliseconds timeout{0};        ///< 0: the client's
};

/// A fused map as received: the header and the .bt bytes (checked against its size and checksum).
struct OctoMapReply {
  v1::OctoMapHeader header;  ///< version, uid, up_to_date, leaf_nodes, resolution, box, offset
  std::string bt;            ///< OctoMap binary file; empty when header.up_to_date()
  std::size_t chunks = 0;
  double round_trip_ms = 0.0;
};

/// A GetTraversability request.
struct TraversabilityCall {
  TraversabilityParams params;              ///< robot limits (max_cells is the server's)
  std::optional<Eigen::AlignedBox3d> bbox;  ///< unset: the map's extent [m]
  bool want_png = false;                    ///< green / red / grey render
  int png_pixels_per_cell = 0;              ///< 0: 4
  bool want_source_png = false;             ///< top-down render by source (UAV / robot)
  std::chrono::milliseconds timeout{0};     ///< 0: the client's
};

struct TraversabilityReply {
  TraversabilityGrid grid;
  std::string png;         ///< PNG file bytes when asked for
  std::string source_png;  ///< PNG file bytes when asked for
  std::uint64_t uid = 0;   ///< of the fused map
};

struct LocalizeCall {
  AlignCall align;                    ///< timeout 0: no deadline for the session
  std::size_t max_submap_points = 0;  ///< 0: the server's default
  std::string session_id;
};

class RobotClient {
 public:
  explicit RobotClient(std::shared_ptr<grpc::Channel> channel, RobotClientOptions options = {});
  /// An insecure (plaintext) channel to HOST:PORT (options.channel's arguments); options.token is
  /// still sent.
  static std::unique_ptr<RobotClient> Connect(const std::string& target,
                                              RobotClientOptions options = {});
  /// A channel to HOST:PORT (options.channel's arguments): TLS when options.tls or any of
  /// ca/cert/key is set, else plaintext.
  /// Errors: NOT_FOUND / INVALID_ARGUMENT for unreadable or malformed PEM files, a key that does
  /// not match its certificate, or a cert without a key.
  static absl::StatusOr<std::unique_ptr<RobotClient>> Create(const std::string& target,
                                                             RobotClientOptions options = {});

  absl::StatusOr<std::vector<v1::MapInfo>> ListMaps();
  absl::StatusOr<v1::MapInfo> GetMapInfo(const std::string& map_id);
  /// Asks the server to load one of its files as `map_id` (returns while LOADING).
  absl::StatusOr<v1::MapInfo> LoadMap(const std::string& map_id, const std::string& server_path);
  /// Streams `map` to the server as `map_id` (returns while LOADING). `on_progress` (optional)
  /// gets the points sent so far after each chunk.
  absl::StatusOr<v1::MapInfo> UploadMap(
      const std::string& map_id, PointsView map,
      const std::function<void(std::size_t sent_points)>& on_progress = {});
  /// Polls GetMapInfo until the map leaves LOADING or `timeout` passes (DEADLINE_EXCEEDED).
  /// `on_poll` (optional) gets each answer while LOADING (its progress in [0,1]).
  absl::StatusOr<v1::MapInfo> WaitForMap(
      const std::string& map_id, std::chrono::milliseconds timeout,
      const std::function<void(const v1::MapInfo&)>& on_poll = {});

  /// Registers `submap` (sub-map frame) into map `map_id`. Errors: INVALID_ARGUMENT (BAD_PARAMS)
  /// at once for a gravity or prior ValidateAlignRequest refuses; the server's status (see the
  /// proto; its ErrorInfo / RetryInfo as payloads: wire::ErrorReason, wire::RetryDelay),
  /// UNAVAILABLE when it cannot be reached. Every call retries "busy, retry later" refusals as
  /// options.retry says.
  absl::StatusOr<AlignReply> Align(const std::string& map_id, PointsView submap,
                                   const AlignCall& call = {});

  /// Runs a Localize session: sends the scans `next_scan` yields (nullopt: the end) from a writer
  /// thread and calls `on_update` for each answer as it arrives. Returns the session's status.
  /// A session refused busy before its first update is retried with the scans sent so far (at
  /// most 64; more: no retry).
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
  v1::FusionService::Stub& fusion_stub() { return *fusion_; }

  /// Fetches the fused map of `map_id` (or a box of it) as OctoMap .bt bytes. Errors: the
  /// server's status (NOT_FOUND, FAILED_PRECONDITION, INVALID_ARGUMENT); DATA_LOSS when the bytes
  /// do not match the header's size or checksum.
  absl::StatusOr<OctoMapReply> GetOctoMap(const std::string& map_id, const OctoMapCall& call = {});
  /// As GetOctoMap, and writes the .bt to `path` (atomically: a temporary file renamed) unless the
  /// known version was current. Errors: those of GetOctoMap; INTERNAL when `path` cannot be
  /// written.
  absl::StatusOr<OctoMapReply> GetOctoMapToFile(const std::string& map_id, const std::string& path,
                                                const OctoMapCall& call = {});
  /// Streams updates of the fused map: `on_update` gets the initial version first, then every
  /// update; returning false ends the watch (then OK). `max_updates` > 0: the server ends it after
  /// that many updates. `timeout` 0: no deadline. Returns the stream's status.
  absl::Status WatchOctoMap(const std::string& map_id,
                            const std::function<bool(const v1::OctoMapUpdate&)>& on_update,
                            std::uint64_t max_updates = 0,
                            std::chrono::milliseconds timeout = std::chrono::milliseconds(0));
  /// The traversability grid of the fused map. Errors: the server's status; INVALID_ARGUMENT for a
  /// malformed grid.
  absl::StatusOr<TraversabilityReply> GetTraversability(const std::string& map_id,
                                                        const TraversabilityCall& call = {});

 private:
  // Sets the deadline (`timeout`; 0: the client's; also 0: `recommended`, 0: none) and the
  // credentials of one call.
  void SetDeadline(grpc::ClientContext* ctx, std::chrono::milliseconds timeout,
                   std::chrono::milliseconds recommended) const;
  // Runs `attempt` again while it fails "busy, retry later" (RESOURCE_EXHAUSTED with RetryInfo)
  // and `may_retry` (if given) agrees, bounded by options_.retry; returns the last status.
  absl::Status RetryBusy(const std::function<absl::Status()>& attempt,
                         const std::function<bool()>& may_retry = nullptr) const;
  // One attempt of the call of the same name.
  absl::StatusOr<AlignReply> AlignOnce(const std::string& map_id, PointsView submap,
                                       const AlignCall& call);
  absl::StatusOr<OctoMapReply> GetOctoMapOnce(const std::string& map_id, const OctoMapCall& call);
  absl::StatusOr<TraversabilityReply> GetTraversabilityOnce(const std::string& map_id,
                                                            const TraversabilityCall& call);
  absl::Status LocalizeOnce(const std::string& map_id,
                            const std::function<std::optional<LocalizeScan>()>& next_scan,
                            const std::function<void(const LocalizeUpdate&)>& on_update,
                            const LocalizeCall& call);
  // Adds the bearer token (if any) to one call.
  void AddCredentials(grpc::ClientContext* ctx) const;
  RobotClientOptions options_;
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<v1::MapService::Stub> maps_;
  std::unique_ptr<v1::AlignmentService::Stub> alignment_;
  std::unique_ptr<grpc::health::v1::Health::Stub> health_;
  std::unique_ptr<v1::FusionService::Stub> fusion_;
};

}  // namespace mapalign::client
