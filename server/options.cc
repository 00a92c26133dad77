#include "server/options.h"

#include <grpc/grpc.h>

#include <algorithm>
#include <climits>
#include <cmath>
#include <cstdint>
#include <set>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/string_view.h"

namespace mapalign::server {
namespace {

absl::Status Bad(absl::string_view flag, absl::string_view why) {
  return absl::InvalidArgumentError(absl::StrCat("--", flag, ": ", why));
}

absl::Status ParseInt(absl::string_view flag, const std::string& v, long long lo, long long hi,
                      long long* out) {
  long long x = 0;
  if (!absl::SimpleAtoi(v, &x) || x < lo || x > hi) {
    return Bad(flag, absl::StrCat("expected an integer in [", lo, ", ", hi, "], got '", v, "'"));
  }
  *out = x;
  return absl::OkStatus();
}

absl::Status ParseDouble(absl::string_view flag, const std::string& v, double* out) {
  double x = 0;
  if (!absl::SimpleAtod(v, &x) || !std::isfinite(x) || x < 0) {
    return Bad(flag, absl::StrCat("expected a non-negative number, got '", v, "'"));
  }
  *out = x;
  return absl::OkStatus();
}

// --fusion-maps: '*' (all), 'none', or comma-separated map ids ([A-Za-z0-9._-]{1,64}).
absl::Status ParseFusionMaps(const std::string& v, ServerOptions* o) {
  o->fusion_maps.clear();
  o->fusion_all_maps = v == "*";
  if (v == "*" || v == "none") return absl::OkStatus();
  std::size_t begin = 0;
  while (begin <= v.size()) {
    const std::size_t end = std::min(v.find(',', begin), v.size());
    const std::string id = v.substr(begin, end - begin);
    const bool valid = !id.empty() && id.size() <= 64 &&
                       id.find_first_not_of(
                           "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz"
                           "0123456789._-") == std::string::npos;
    if (!valid) {
      return Bad("fusion-maps", absl::StrCat("expected *, none or map ids ([A-Za-z0-9._-]{1,64}) "
                                             "separated by commas, got '",
                                             v, "'"));
    }
    o->fusion_maps.insert(id);
    begin = end + 1;
  }
  return absl::OkStatus();
}

bool ValidHostPort(const std::string& s) {
  const auto colon = s.rfind(':');
  if (colon == std::string::npos || colon == 0 || colon + 1 == s.size()) return false;
  int port = 0;
  return absl::SimpleAtoi(s.substr(colon + 1), &port) && port >= 0 && port <= 65535;
}

}  // namespace

const char* ServerUsage() {
  return R"(usage: mapalign-server [options]   (--help: this text; --version)
  --listen HOST:PORT        gRPC address (default 127.0.0.1:50051; port 0: any free port)
  --map ID=PATH             map to load at start (repeatable); health NOT_SERVING until all READY;
                            one that fails to load ends the server (exit 1) unless
  --keep-serving-on-map-failure   ... is given: then it stays FAILED and health ignores it
  --cache-dir DIR           map index cache (content hash + feature parameters); default none
  --workers N               alignments running at once (default 2)
  --max-queue N             alignments waiting for a worker (default 8); more: RESOURCE_EXHAUSTED
  --metrics HOST:PORT       Prometheus /metrics exposer (default: none)
  --preset NAME             preset the maps are indexed with (default "default")
  --voxel-size M            working voxel size [m] (default: chosen from each map from its
                            median point spacing; README, Presets)
  --descriptor-radius M     descriptor support radius [m] (default: 5 x voxel)
  --threads N               OpenMP threads per alignment (default 0: all cores)
  --max-points N            points per sub-map (default 2000000)
  --max-map-points N        points per uploaded map (default 50000000)
  --max-bytes N             gRPC receive limit per message [bytes] (default 4194304)
  --units metres|feet       unit of LAS map files (default metres)
  --port-file PATH          write the bound port there once listening
  --shutdown-grace S        seconds in-flight RPCs get on SIGINT/SIGTERM (default 5)
  --log-level LEVEL         trace, debug, info, warn, error (default info)
fused OctoMap (FusionService):
  --fusion-resolution M     voxel edge of the fused maps [m] (default 0.2)
  --fusion-min-confidence C Localize scans are fused while the session's best placement has
                            at least this probability (default 0.5; docs/evaluation.md,
                            Calibration; above 1: never)
  --fusion-snapshot-interval S  changed fused maps are saved to --cache-dir every S seconds
                            (default 60; 0: at shutdown only)
  --fusion-maps ID,...|*|none  maps whose fused map this replica writes (default *: all);
                            several replicas: exactly one owner per map (docs/deployment.md)
  --fusion-owner ID=HOST:PORT  address of the replica that owns map ID's fused map (repeatable;
                            sent in NOT_FUSION_OWNER's ErrorInfo metadata "owner")
  --health-listen HOST:PORT plaintext listener with only grpc.health.v1, for Kubernetes' gRPC
                            probes when the main port uses TLS (default: none)
security (TLS and --tokens are required unless --insecure is given):
  --tls-cert FILE           PEM server certificate chain
  --tls-key FILE            PEM private key of the certificate
  --tls-client-ca FILE      PEM CA bundle: clients must present a certificate it signed (mTLS)
  --tokens FILE             bearer tokens, one 'TOKEN ROBOT_ID robot|operator' a line ('#' comments)
  --insecure                allow plaintext and/or no tokens (loopback tests, demos); warns at start
  --map-root DIR            LoadMap paths must lie under DIR (symlinks resolved); default: any
limits (per request unless said otherwise):
  --max-chunks N            messages per Align/UploadMap stream (default 100000)
  --max-stream-seconds S    receive phase of an Align/UploadMap stream (default 300)
  --max-session-seconds S   length of a Localize session (default 3600)
  --idle-timeout S          a stream with no message for S seconds ends (default 30)
  --max-streams N           Align/UploadMap streams receiving at once (default 32)
  --max-sessions N          Localize sessions at once (default 8)
  --max-uploads N           UploadMap streams at once (default 1)
  --max-coordinate M        largest |x|,|y|,|z| of a point after recentring [m] (default 1e6)
  --max-map-file-bytes N    largest map file LoadMap/--map reads (default 8589934592)
  --busy-retry-delay S      RetryInfo delay sent with "busy, retry later" RESOURCE_EXHAUSTED
                            (full queue, stream/session slots, fusion pool) (default 1)
connections (docs/deployment.md, Connections):
  --keepalive-time-s S      ping a connection idle for S seconds (default 30; 0: never)
  --keepalive-timeout-s S   close a connection whose ping is unanswered for S s (default 10)
  --keepalive-min-ping-interval-s S  client pings closer than S s apart are strikes
                            (default 15; RobotClient pings every 30 s)
  --keepalive-max-ping-strikes N  strikes before GOAWAY too_many_pings (default 2; 0: no limit)
  --max-connection-age-s S  GOAWAY after S s (+-10% jitter): new calls reconnect and are
                            re-balanced, so added replicas get traffic (default 600; 0: never)
  --max-connection-age-grace-s S  calls open at that GOAWAY may run S s more, then end with
                            UNAVAILABLE (default: --max-session-seconds, 3600, so the age cuts
                            no Localize session short; WatchOctoMap streams end then)
)";
}

absl::StatusOr<ServerOptions> ParseServerFlags(int argc, const char* const* argv, bool* help) {
  ServerOptions o;
  *help = false;
  std::set<std::string> ids;
  bool grace_given = false;
  for (int i = 1; i < argc; ++i) {
    std::string arg = argv[i];
    if (arg == "--help" || arg == "-h") {
      *help = true;
      return o;
    }
    if (arg == "--insecure") {
      o.insecure = true;
      continue;
    }
    if (arg == "--keep-serving-on-map-failure") {
      o.keep_serving_on_map_failure = true;
      continue;
    }
    if (arg.rfind("--", 0) != 0) {
      return absl::InvalidArgumentError(absl::StrCat("unexpected argument '", arg, "'"));
    }
    std::string key = arg.substr(2), value;
    if (const auto eq = key.find('='); eq != std::string::npos) {
      value = key.substr(eq + 1);
      key = key.substr(0, eq);
    } else {
      if (i + 1 >= argc) return Bad(key, "missing value");
      value = argv[++i];
    }
    long long n = 0;
    absl::Status s;
    if (key == "listen") {
      if (!ValidHostPort(value))
        return Bad(key, absl::StrCat("expected HOST:PORT, got '", value, "'"));
      o.listen = value;
    } else if (key == "map") {
      const auto eq = value.find('=');
      if (eq == std::string::npos || eq == 0 || eq + 1 == value.size()) {
        return Bad(key, absl::StrCat("expected ID=PATH, got '", value, "'"));
      }
      MapSpec m{value.substr(0, eq), value.substr(eq + 1)};
      if (!ids.insert(m.id).second) return Bad(key, absl::StrCat("duplicate map id '", m.id, "'"));
      o.maps.push_back(std::move(m));
    } else if (key == "cache-dir") {
      o.cache_dir = value;
    } else if (key == "workers") {
      s = ParseInt(key, value, 1, 256, &n);
      o.workers = static_cast<int>(n);
    } else if (key == "max-queue") {
      s = ParseInt(key, value, 0, 100000, &n);
      o.max_queue = static_cast<int>(n);
    } else if (key == "metrics") {
      if (!value.empty() && !ValidHostPort(value)) {
        return Bad(key, absl::StrCat("expected HOST:PORT, got '", value, "'"));
      }
      o.metrics = value;
    } else if (key == "preset") {
      o.preset = value;
    } else if (key == "voxel-size") {
      s = ParseDouble(key, value, &o.voxel_size);
      if (s.ok() && o.voxel_size <= 0) s = Bad(key, "must be > 0");
    } else if (key == "descriptor-radius") {
      s = ParseDouble(key, value, &o.descriptor_radius);
    } else if (key == "threads") {
      s = ParseInt(key, value, 0, 1024, &n);
      o.threads = static_cast<int>(n);
    } else if (key == "max-points") {
      s = ParseInt(key, value, 1, 1LL << 40, &n);
      o.max_points = static_cast<std::size_t>(n);
    } else if (key == "max-map-points") {
      s = ParseInt(key, value, 1, 1LL << 40, &n);
      o.max_map_points = static_cast<std::size_t>(n);
    } else if (key == "max-bytes") {
      s = ParseInt(key, value, 4096, 1LL << 30, &n);
      o.max_message_bytes = static_cast<int>(n);
    } else if (key == "units") {
      if (value == "feet" || value == "ft") {
        o.units = LengthUnit::kFeet;
      } else if (value == "metres" || value == "meters" || value == "m") {
        o.units = LengthUnit::kMetres;
      } else {
        return Bad(key, absl::StrCat("expected metres or feet, got '", value, "'"));
      }
    } else if (key == "port-file") {
      o.port_file = value;
    } else if (key == "shutdown-grace") {
      s = ParseDouble(key, value, &o.shutdown_grace_s);
    } else if (key == "fusion-resolution") {
      s = ParseDouble(key, value, &o.fusion_resolution);
      if (s.ok() && !(o.fusion_resolution >= 0.01 && o.fusion_resolution <= 10.0)) {
        s = Bad(key, "must be in [0.01, 10] m");
      }
    } else if (key == "fusion-min-confidence") {
      s = ParseDouble(key, value, &o.fusion_min_confidence);
    } else if (key == "fusion-snapshot-interval") {
      s = ParseDouble(key, value, &o.fusion_snapshot_interval_s);
    } else if (key == "fusion-maps") {
      s = ParseFusionMaps(value, &o);
    } else if (key == "fusion-owner") {
      const auto eq = value.find('=');
      if (eq == std::string::npos || eq == 0 || !ValidHostPort(value.substr(eq + 1))) {
        return Bad(key, absl::StrCat("expected ID=HOST:PORT, got '", value, "'"));
      }
      o.fusion_owners[value.substr(0, eq)] = value.substr(eq + 1);
    } else if (key == "busy-retry-delay") {
      s = ParseDouble(key, value, &o.busy_retry_delay_s);
      if (s.ok() && o.busy_retry_delay_s > 3600) s = Bad(key, "must be at most 3600 s");
    } else if (key == "keepalive-time-s") {
      s = ParseDouble(key, value, &o.keepalive_time_s);
    } else if (key == "keepalive-timeout-s") {
      s = ParseDouble(key, value, &o.keepalive_timeout_s);
      if (s.ok() && o.keepalive_timeout_s <= 0) s = Bad(key, "must be > 0");
    } else if (key == "keepalive-min-ping-interval-s") {
      s = ParseDouble(key, value, &o.keepalive_min_ping_interval_s);
    } else if (key == "keepalive-max-ping-strikes") {
      s = ParseInt(key, value, 0, 1000, &n);
      o.keepalive_max_ping_strikes = static_cast<int>(n);
    } else if (key == "max-connection-age-s") {
      s = ParseDouble(key, value, &o.max_connection_age_s);
    } else if (key == "max-connection-age-grace-s") {
      s = ParseDouble(key, value, &o.max_connection_age_grace_s);
      grace_given = true;
    } else if (key == "health-listen") {
      if (!ValidHostPort(value)) {
        return Bad(key, absl::StrCat("expected HOST:PORT, got '", value, "'"));
      }
      o.health_listen = value;
    } else if (key == "log-level") {
      static const std::set<std::string> kLevels = {"trace", "debug", "info",
                                                    "warn",  "error", "off"};
      if (kLevels.count(value) == 0) return Bad(key, absl::StrCat("unknown level '", value, "'"));
      o.log_level = value;
    } else if (key == "tls-cert") {
      o.tls_cert = value;
    } else if (key == "tls-key") {
      o.tls_key = value;
    } else if (key == "tls-client-ca") {
      o.tls_client_ca = value;
    } else if (key == "tokens") {
      o.tokens_file = value;
    } else if (key == "map-root") {
      o.map_root = value;
    } else if (key == "max-chunks") {
      s = ParseInt(key, value, 1, 1LL << 32, &n);
      o.max_chunks = static_cast<std::size_t>(n);
    } else if (key == "max-stream-seconds") {
      s = ParseDouble(key, value, &o.max_stream_s);
      if (s.ok() && o.max_stream_s <= 0) s = Bad(key, "must be > 0");
    } else if (key == "max-session-seconds") {
      s = ParseDouble(key, value, &o.max_session_s);
      if (s.ok() && o.max_session_s <= 0) s = Bad(key, "must be > 0");
    } else if (key == "idle-timeout") {
      s = ParseDouble(key, value, &o.idle_timeout_s);
      if (s.ok() && o.idle_timeout_s <= 0) s = Bad(key, "must be > 0");
    } else if (key == "max-streams") {
      s = ParseInt(key, value, 1, 100000, &n);
      o.max_streams = static_cast<int>(n);
    } else if (key == "max-sessions") {
      s = ParseInt(key, value, 1, 100000, &n);
      o.max_sessions = static_cast<int>(n);
    } else if (key == "max-uploads") {
      s = ParseInt(key, value, 1, 1000, &n);
      o.max_uploads = static_cast<int>(n);
    } else if (key == "max-coordinate") {
      s = ParseDouble(key, value, &o.max_abs_coordinate);
      if (s.ok() && o.max_abs_coordinate <= 0) s = Bad(key, "must be > 0");
    } else if (key == "max-map-file-bytes") {
      s = ParseInt(key, value, 1, 1LL << 50, &n);
      o.max_map_file_bytes = static_cast<std::uint64_t>(n);
    } else {
      return absl::InvalidArgumentError(absl::StrCat("unknown flag --", key));
    }
    if (!s.ok()) return s;
  }
  // By default the grace covers the longest call the server allows, so the age ends none early.
  if (!grace_given) o.max_connection_age_grace_s = std::max(o.max_session_s, o.max_stream_s);
  if (o.tls_cert.empty() != o.tls_key.empty()) {
    return absl::InvalidArgumentError("--tls-cert and --tls-key go together");
  }
  if (!o.tls_client_ca.empty() && o.tls_cert.empty()) {
    return absl::InvalidArgumentError("--tls-client-ca needs --tls-cert and --tls-key");
  }
  if (!o.insecure && (o.tls_cert.empty() || o.tokens_file.empty())) {
    return absl::InvalidArgumentError(
        "refusing to start without TLS and tokens: give --tls-cert, --tls-key and --tokens, or "
        "--insecure to run without them (loopback tests and demos only)");
  }
  return o;
}

std::vector<std::pair<std::string, int>> ServerChannelArgs(const ServerOptions& options) {
  // Seconds to the int milliseconds of a channel argument (at most ~24 days).
  auto ms = [](double s) {
    return static_cast<int>(std::min(s * 1000.0, static_cast<double>(INT32_MAX)));
  };
  std::vector<std::pair<std::string, int>> args = {
      // Enforcement of client pings: RobotClient pings idle channels too (NAT, radio links), so
      // they are allowed without calls, at least keepalive_min_ping_interval_s apart.
      {GRPC_ARG_KEEPALIVE_PERMIT_WITHOUT_CALLS, 1},
      {GRPC_ARG_HTTP2_MIN_RECV_PING_INTERVAL_WITHOUT_DATA_MS,
       ms(options.keepalive_min_ping_interval_s)},
      {GRPC_ARG_HTTP2_MAX_PING_STRIKES, options.keepalive_max_ping_strikes},
  };
  if (options.keepalive_time_s > 0) {
    args.push_back({GRPC_ARG_KEEPALIVE_TIME_MS, ms(options.keepalive_time_s)});
    args.push_back({GRPC_ARG_KEEPALIVE_TIMEOUT_MS, ms(options.keepalive_timeout_s)});
    // Keep pinging a connection with no calls (gRPC stops after 2 pings without data otherwise).
    args.push_back({GRPC_ARG_HTTP2_MAX_PINGS_WITHOUT_DATA, 0});
  }
  if (options.max_connection_age_s > 0) {
    args.push_back({GRPC_ARG_MAX_CONNECTION_AGE_MS, ms(options.max_connection_age_s)});
    args.push_back({GRPC_ARG_MAX_CONNECTION_AGE_GRACE_MS, ms(options.max_connection_age_grace_s)});
  }
  return args;
}

bool WritesFusedMap(const ServerOptions& options, const std::string& map_id) {
  return options.fusion_all_maps || options.fusion_maps.count(map_id) > 0;
}

}  // namespace mapalign::server
