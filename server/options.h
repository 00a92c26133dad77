// Options of mapalign-server, filled from flags in main and passed down (no globals).
#pragma once

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <map>
#include <set>
#include <string>
#include <utility>
#include <vector>

#include "absl/status/statusor.h"
#include "core/cloud/io.h"

namespace mapalign::server {

/// A map to load at start: --map ID=PATH.
struct MapSpec {
  std::string id;
  std::string path;
};

struct ServerOptions {
  std::string listen = "127.0.0.1:50051";  ///< HOST:PORT; port 0 picks a free one
  std::vector<MapSpec> maps;               ///< loaded at start; health is NOT_SERVING until READY
  std::string cache_dir;                   ///< map index cache; empty: no cache
  int workers = 2;                         ///< alignments running at once
  int max_queue = 8;               ///< alignments waiting beyond those; more: RESOURCE_EXHAUSTED
  std::string metrics;             ///< HOST:PORT of the Prometheus exposer; empty: none
  std::string preset = "default";  ///< preset the maps are indexed with
  double voxel_size = 0.0;         ///< [m]; 0: chosen from each map's point spacing
  double descriptor_radius = 0.0;  ///< [m]; 0: derived from the voxel size
  int threads = 0;                 ///< OpenMP threads per alignment; 0: all cores
  std::size_t max_points = 2'000'000;       ///< points per sub-map (Align)
  std::size_t max_map_points = 50'000'000;  ///< points per uploaded map (UploadMap)
  int max_message_bytes = 4 << 20;          ///< gRPC receive limit per message [bytes]
  LengthUnit units = LengthUnit::kMetres;   ///< unit of LAS map files
  std::string port_file;                    ///< written with the bound port once listening
  double shutdown_grace_s = 5.0;            ///< in-flight RPCs get this long at shutdown [s]
  std::string log_level = "info";           ///< spdlog level
  double fusion_resolution = 0.2;           ///< voxel edge of the fused maps [m]
  /// Localize scans are inserted into the fused map while the session's best placement has at
  /// least this probability (the session's belief, HypothesisTracker): more likely right than
  /// not. The confidence model keeps every wrong hypothesis of its fit set under 0.45
  /// (docs/evaluation.md, Calibration). A wrong pose would write phantom obstacles into every
  /// robot's map.
  double fusion_min_confidence = 0.5;
  double fusion_snapshot_interval_s = 60.0;  ///< changed fused maps saved this often [s]; 0: exit
  /// Maps whose fused map this replica writes (--fusion-maps): with several replicas every map has
  /// exactly one owner (docs/deployment.md). true: every map (a single server).
  bool fusion_all_maps = true;
  std::set<std::string> fusion_maps;  ///< owned map ids when !fusion_all_maps (empty: none)
  /// HOST:PORT of a plaintext listener serving only grpc.health.v1 (Kubernetes' native gRPC
  /// probes cannot speak TLS); empty: none.
  std::string health_listen;

  // Transport and identity (see server/auth.h for the token file format).
  std::string tls_cert;       ///< PEM server certificate chain; empty: plaintext (needs insecure)
  std::string tls_key;        ///< PEM private key of tls_cert
  std::string tls_client_ca;  ///< PEM CA: clients must present a certificate it signed (mTLS)
  std::string tokens_file;    ///< bearer tokens (token robot_id role); empty: none (needs insecure)
  bool insecure = false;      ///< --insecure: allow running without TLS or tokens (warned at start)
  std::string map_root;       ///< LoadMap paths must lie under it; empty: any readable path

  // Hostile-input limits (per request unless said otherwise).
  std::size_t max_chunks = 100'000;               ///< messages per Align/UploadMap stream
  double max_stream_s = 300.0;                    ///< Align/UploadMap receive phase [s]
  double max_session_s = 3600.0;                  ///< Localize session [s]
  double idle_timeout_s = 30.0;                   ///< no message from the client for this long [s]
  int max_streams = 32;                           ///< Align/UploadMap streams receiving at once
  int max_sessions = 8;                           ///< Localize sessions at once
  int max_uploads = 1;                            ///< UploadMap streams at once (maps are large)
  double max_abs_coordinate = 1e6;                ///< |x|,|y|,|z| of a received or loaded point [m]
  std::uint64_t max_map_file_bytes = 8ULL << 30;  ///< LoadMap / --map file size [bytes]
  /// RetryInfo.retry_delay of "busy, retry later" refusals (RESOURCE_EXHAUSTED: full worker queue,
  /// stream or session slots, busy fusion pool) [s].
  double busy_retry_delay_s = 1.0;

  // Connections (gRPC channel arguments of the listeners; docs/deployment.md).
  /// The server pings a connection idle this long, to find robots gone off the radio link [s];
  /// 0: no server pings.
  double keepalive_time_s = 30.0;
  double keepalive_timeout_s = 10.0;  ///< a ping unanswered this long closes the connection [s]
  /// Client pings closer together than this count as strikes (with or without calls in flight);
  /// RobotClient pings every 30 s by default, so it never strikes [s].
  double keepalive_min_ping_interval_s = 15.0;
  /// Strikes after which the server closes the connection (GOAWAY too_many_pings); 0: no limit.
  int keepalive_max_ping_strikes = 2;
  /// A connection older than this gets GOAWAY: new calls move to a new connection (re-resolved
  /// and re-balanced, so replicas the HPA adds get traffic); gRPC adds +-10% jitter [s]. 0: never.
  double max_connection_age_s = 600.0;
  /// Calls still open on a connection that got its GOAWAY may run this long; then they end with
  /// UNAVAILABLE. Default: --max-session-seconds, so no Localize session is cut short by it [s].
  double max_connection_age_grace_s = 3600.0;
  /// A --map that fails to load at start: false: the server exits non-zero (RunServer returns its
  /// error); true: it is logged, stays FAILED and health ignores it.
  bool keep_serving_on_map_failure = false;
  /// Address (HOST:PORT) of the replica that owns each fused map this one does not write
  /// (--fusion-owner ID=HOST:PORT): given to clients in NOT_FUSION_OWNER's ErrorInfo metadata.
  std::map<std::string, std::string> fusion_owners;
};

/// The channel arguments (name, value) every listener of `options` is built with: keepalive
/// pings and their enforcement, and the connection age with its grace.
std::vector<std::pair<std::string, int>> ServerChannelArgs(const ServerOptions& options);

/// The --help text (CLI11): every flag with its rule and default, an example, the exit codes.
std::string ServerUsage();

/// Parses argv[1..] (CLI11: --key value or --key=value; a flag given twice: the last counts, but
/// --map and --fusion-owner are repeatable; --insecure and --keep-serving-on-map-failure take no
/// value). With -h or --help anywhere as a flag, `*help` is set, and with --version `*version`
/// (when not null): then the defaults are returned (OK), whatever the other flags say. Errors:
/// INVALID_ARGUMENT (naming the flag) for an unknown flag, a stray argument, a missing or malformed
/// value, a duplicate map id, TLS halves, or neither TLS (--tls-cert,
/// --tls-key) with --tokens nor --insecure. Never throws.
absl::StatusOr<ServerOptions> ParseServerFlags(int argc, const char* const* argv, bool* help,
                                               bool* version = nullptr);

/// RetryInfo delay of the server's "busy, retry later" refusals (busy_retry_delay_s).
inline std::chrono::milliseconds BusyRetryDelay(const ServerOptions& options) {
  return std::chrono::milliseconds(static_cast<long long>(options.busy_retry_delay_s * 1000));
}

/// True when this replica writes the fused map of `map_id` (--fusion-maps).
bool WritesFusedMap(const ServerOptions& options, const std::string& map_id);

}  // namespace mapalign::server
