#include "client/load/flags.h"

#include <arpa/inet.h>

#include <cctype>
#include <cmath>
#include <fstream>
#include <nlohmann/json.hpp>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "net/token.h"
#include "proto/wire.h"
#include "tools/common/args.h"

namespace mapalign::load {

const char kUsage[] =
    R"(usage: mapalign-load --server HOST:PORT --map-id ID [options]   (--help; --version)

Keeps C calls in flight (gRPC callback API, one channel) and reports their latency and status codes.
  --server HOST:PORT      target (default $MAPALIGN_SERVER, else 127.0.0.1:50051); loopback
                          only unless --allow-remote
  --allow-remote          permit a non-loopback target (only a server you run)
  --map-id ID             map to align against (required)
  --concurrency C         calls in flight (1..256, default 4)
  --requests N            stop after N calls (1..100000; default 100 without --duration)
  --duration S            stop issuing after S seconds (0 < S <= 600)
  --max-time S            cancel what is still running after S seconds (default duration + timeout,
                          at most 900)
  --timeout S             deadline of each call (default 60)
  --submap FILE           sub-map to send (.pcd/.ply/.las); in its own frame
  --points N[,N...]       crop sizes: each call sends the N points of the sub-map nearest (in x, y) to
                          its centroid, cycling through the sizes; without --submap a structured
                          scene (not the server's map) is generated per size
  --mix align=A,localize=L  share of each call kind (default align=1); deterministic interleave
  --localize-scans K      scans a Localize session splits its sub-map into (default 2, 1..64)
  --preset NAME           per-call preset (must match the map's; default: the map's)
  --voxel-size M          per-call voxel size (default: the map's)
  --truth FILE            JSON [16 numbers] or {"T_map_submap": [16]}: count answers within
                          --tolerance T,R (default 1 m, 5 deg) of it
  --tolerance T,R         translation [m], rotation [deg] for --truth
  --wait-ready S          wait up to S seconds for health SERVING and the map READY (default 0)
  --seed N                seed of the generated scenes (default 1)
  --json FILE             also write the report as JSON
  --ca FILE | --tls       TLS with this CA (or the system roots); --cert FILE --key FILE: mutual TLS
  --token-file FILE       bearer token (the file's first line) sent with every call; default
                          $MAPALIGN_TOKEN_FILE
  --quiet                 no report on stdout (with --json)

Exit codes: 0 the run completed (whatever the status codes; see the report), 2 bad flags or input
(also an unknown map or a refused token before the run), 3 the server could not be reached or the
map is not READY before the run, 1 internal error.
)";

bool IsLoopbackTarget(std::string target) {
  if (target.rfind("unix:", 0) == 0 || target.rfind("unix-abstract:", 0) == 0) return true;
  for (const char* scheme : {"dns:///", "dns:", "ipv4:", "ipv6:"}) {
    if (target.rfind(scheme, 0) == 0) {
      target = target.substr(std::string(scheme).size());
      break;
    }
  }
  std::string host;
  if (!target.empty() && target[0] == '[') {
    const auto close = target.find(']');
    if (close == std::string::npos) return false;
    host = target.substr(1, close - 1);
  } else {
    const auto colon = target.rfind(':');
    host = colon == std::string::npos ? target : target.substr(0, colon);
  }
  if (host == "localhost" || host == "ip6-localhost" || host == "ip6-loopback") return true;
  in_addr v4{};
  if (inet_pton(AF_INET, host.c_str(), &v4) == 1) {
    return (ntohl(v4.s_addr) >> 24) == 127;  // 127.0.0.0/8
  }
  in6_addr v6{};
  if (inet_pton(AF_INET6, host.c_str(), &v6) == 1) return IN6_IS_ADDR_LOOPBACK(&v6);
  return false;
}

namespace {

absl::StatusOr<Eigen::Isometry3d> ReadTruth(const std::string& path) {
  std::ifstream f(path);
  if (!f) return absl::NotFoundError(absl::StrCat("--truth: cannot read '", path, "'"));
  nlohmann::json j = nlohmann::json::parse(f, nullptr, /*allow_exceptions=*/false);
  if (j.is_object() && j.contains("T_map_submap")) j = j["T_map_submap"];
  if (!j.is_array() || j.size() != 16) {
    return absl::InvalidArgumentError("--truth: expected 16 numbers or {\"T_map_submap\": [16]}");
  }
  google::protobuf::RepeatedField<double> m;
  for (const auto& v : j) {
    if (!v.is_number()) return absl::InvalidArgumentError("--truth: not a number");
    m.Add(v.get<double>());
  }
  auto T = wire::PoseFromProto(m);
  if (!T.ok()) return absl::InvalidArgumentError(absl::StrCat("--truth: ", T.status().message()));
  return *T;
}

absl::Status ParseMix(const std::string& s, double* localize_share) {
  double align = 0.0, localize = 0.0;
  for (absl::string_view part : absl::StrSplit(s, ',')) {
    const std::vector<std::string> kv = absl::StrSplit(part, '=');
    double w = 0.0;
    if (kv.size() != 2 || !absl::SimpleAtod(kv[1], &w) || !std::isfinite(w) || w < 0) {
      return absl::InvalidArgumentError(
          absl::StrCat("--mix: expected align=A,localize=L, got '", s, "'"));
    }
    if (kv[0] == "align") {
      align = w;
    } else if (kv[0] == "localize") {
      localize = w;
    } else {
      return absl::InvalidArgumentError(absl::StrCat("--mix: unknown kind '", kv[0], "'"));
    }
  }
  if (align + localize <= 0) return absl::InvalidArgumentError("--mix: all shares are zero");
  *localize_share = localize / (align + localize);
  return absl::OkStatus();
}

}  // namespace

absl::StatusOr<RunOptions> ParseFlags(int argc, char** argv) {
  const std::set<std::string> valued = {
      "server",  "map-id",    "concurrency", "requests",  "duration", "max-time",
      "timeout", "submap",    "points",      "mix",       "preset",   "voxel-size",
      "truth",   "tolerance", "wait-ready",  "seed",      "json",     "localize-scans",
      "ca",      "cert",      "key",         "token-file"};
  const std::set<std::string> flags = {"allow-remote", "quiet", "tls"};
  auto a = tools::Args::Parse(argc, argv, 1, valued, flags);
  if (!a.ok()) return a.status();
  RunOptions o;
  o.server = a->Get("server").value_or(tools::EnvValue("MAPALIGN_SERVER").value_or(o.server));
  o.allow_remote = a->Has("allow-remote");
  if (!a->Has("map-id")) return absl::InvalidArgumentError("--map-id is required");
  o.map_id = *a->Get("map-id");
  auto conc = a->GetInt("concurrency", 4);
  auto req = a->GetInt("requests", 0);
  auto dur = a->GetDouble("duration", 0.0);
  auto max_time = a->GetDouble("max-time", 0.0);
  auto timeout = a->GetDouble("timeout", 60.0);
  auto voxel = a->GetDouble("voxel-size", 0.0);
  auto wait = a->GetDouble("wait-ready", 0.0);
  auto seed = a->GetInt("seed", 1);
  auto scans = a->GetInt("localize-scans", 2);
  for (const absl::Status& s :
       {conc.status(), req.status(), dur.status(), max_time.status(), timeout.status(),
        voxel.status(), wait.status(), seed.status(), scans.status()}) {
    if (!s.ok()) return s;
  }
  if (*conc < 1 || *conc > kMaxConcurrency) {
    return absl::InvalidArgumentError(absl::StrCat("--concurrency must be 1..", kMaxConcurrency));
  }
  if (a->Has("requests") && (*req < 1 || *req > kMaxRequests)) {
    return absl::InvalidArgumentError(absl::StrCat("--requests must be 1..", kMaxRequests));
  }
  if (a->Has("duration") && !(*dur > 0 && *dur <= kMaxDurationS)) {
    return absl::InvalidArgumentError(
        absl::StrCat("--duration must be in (0, ", kMaxDurationS, "]"));
  }
  if (a->Has("max-time") && !(*max_time > 0 && *max_time <= kMaxRunTimeS)) {
    return absl::InvalidArgumentError(
        absl::StrCat("--max-time must be in (0, ", kMaxRunTimeS, "]"));
  }
  if (!(*timeout > 0 && *timeout <= kMaxRunTimeS)) {
    return absl::InvalidArgumentError(absl::StrCat("--timeout must be in (0, ", kMaxRunTimeS, "]"));
  }
  if (a->Has("voxel-size") && !(*voxel > 0)) {
    return absl::InvalidArgumentError("--voxel-size must be > 0");
  }
  if (*wait < 0 || *wait > kMaxRunTimeS) {
    return absl::InvalidArgumentError("--wait-ready must be in [0, 900]");
  }
  if (*seed < 0) return absl::InvalidArgumentError("--seed must be >= 0");
  if (*scans < 1 || *scans > 64)
    return absl::InvalidArgumentError("--localize-scans must be 1..64");
  o.concurrency = static_cast<int>(*conc);
  o.requests = a->Has("requests") ? *req : (a->Has("duration") ? 0 : 100);
  o.duration_s = *dur;
  o.timeout_s = *timeout;
  o.max_time_s =
      a->Has("max-time")
          ? *max_time
          : std::min(kMaxRunTimeS, (o.duration_s > 0 ? o.duration_s : kMaxDurationS) + o.timeout_s);
  o.voxel_size = *voxel;
  o.wait_ready_s = *wait;
  o.seed = static_cast<std::uint64_t>(*seed);
  o.localize_scans = static_cast<int>(*scans);
  o.preset = a->Get("preset").value_or("");
  o.submap = a->Get("submap").value_or("");
  o.json_path = a->Get("json").value_or("");
  o.quiet = a->Has("quiet");
  if (o.quiet && o.json_path.empty()) {
    return absl::InvalidArgumentError("--quiet needs --json (or there is no report)");
  }
  if (auto p = a->Get("points")) {
    for (absl::string_view part : absl::StrSplit(*p, ',')) {
      long long n = 0;
      if (!absl::SimpleAtoi(part, &n) || n < 100 || n > static_cast<long long>(kMaxPoints)) {
        return absl::InvalidArgumentError(
            absl::StrCat("--points: expected sizes in [100, ", kMaxPoints, "], got '", *p, "'"));
      }
      o.points.push_back(static_cast<std::size_t>(n));
    }
  }
  if (o.submap.empty() && o.points.empty()) {
    return absl::InvalidArgumentError("give --submap FILE and/or --points N");
  }
  if (auto m = a->Get("mix")) {
    if (absl::Status s = ParseMix(*m, &o.localize_share); !s.ok()) return s;
  }
  if (auto t = a->Get("truth")) {
    auto T = ReadTruth(*t);
    if (!T.ok()) return T.status();
    o.truth = *T;
  }
  if (auto t = a->Get("tolerance")) {
    const std::vector<std::string> parts = absl::StrSplit(*t, ',');
    if (parts.size() != 2 || !absl::SimpleAtod(parts[0], &o.tol_translation) ||
        !absl::SimpleAtod(parts[1], &o.tol_rotation_deg) || !(o.tol_translation > 0) ||
        !(o.tol_rotation_deg > 0)) {
      return absl::InvalidArgumentError("--tolerance: expected T,R (metres, degrees), both > 0");
    }
  }
  o.connection.tls = a->Has("tls");
  o.connection.ca = a->Get("ca").value_or("");
  o.connection.cert = a->Get("cert").value_or("");
  o.connection.key = a->Get("key").value_or("");
  std::optional<std::string> token_file = a->Get("token-file");
  if (!token_file) token_file = tools::EnvValue("MAPALIGN_TOKEN_FILE");
  if (token_file) {
    auto token = net::ReadTokenFile(*token_file);
    if (!token.ok())
      return absl::InvalidArgumentError(absl::StrCat("--token-file: ", token.status().message()));
    o.connection.token = std::move(*token);
  }
  if (!o.allow_remote && !IsLoopbackTarget(o.server)) {
    return absl::InvalidArgumentError(
        absl::StrCat("--server ", o.server,
                     " is not a loopback address (127.0.0.0/8, localhost, [::1]); load runs only "
                     "go to a server on this machine unless --allow-remote is given"));
  }
  return o;
}

}  // namespace mapalign::load
