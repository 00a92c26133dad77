#include "client/load/flags.h"

#include <arpa/inet.h>

#include <CLI/CLI.hpp>
#include <cctype>
#include <cmath>
#include <fstream>
#include <limits>
#include <nlohmann/json.hpp>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "core/util/version.h"
#include "net/token.h"
#include "proto/wire.h"
#include "tools/common/args.h"
#include "tools/common/cli.h"

namespace mapalign::load {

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

// The raw values of the flags that need more than CLI11's checks (or whose presence matters).
struct RawFlags {
  long long requests = 0;
  double duration_s = 0.0;
  double max_time_s = 0.0;
  double voxel_size = 0.0;
  long long seed = 1;
  std::string points, mix, truth, tolerance, token_file;
};

// Every flag of mapalign-load, bound to `o` and `raw`, with its help text and range.
void Declare(CLI::App* app, RunOptions* o, RawFlags* raw) {
  tools::ApplyCliConventions(app);
  app->description(
      "Keeps C Align / Localize calls in flight on one channel (gRPC callback API) and reports\n"
      "their count, requests/s, latency (fastest, slowest, average, p50, p90, p99) and status\n"
      "codes.");
  app->footer(
      "Example:\n"
      "  mapalign-load --server 127.0.0.1:50051 --map-id site --points 20000 --concurrency 8 \\\n"
      "    --requests 200 --json load.json\n\n"
      "Exit codes: 0 the run completed (whatever the status codes; see the report), 2 bad flags\n"
      "or input (also an unknown map or a refused token before the run), 3 the server could not\n"
      "be reached or the map is not READY before the run, 1 internal error.");
  app->set_version_flag("--version", VersionLine("mapalign-load"), "version and commit");
  app->add_option("--server", o->server,
                  "HOST:PORT (default $MAPALIGN_SERVER, else 127.0.0.1:50051); loopback only "
                  "unless --allow-remote");
  app->add_flag("--allow-remote", o->allow_remote,
                "permit a non-loopback target (only a server you run)");
  app->add_option("--map-id", o->map_id, "map to align against")->required();
  app->add_option("--concurrency", o->concurrency, "calls in flight")
      ->check(CLI::Range(1LL, kMaxConcurrency))
      ->default_str("4");
  app->add_option("--requests", raw->requests,
                  "stop after N calls (default 100 without --duration)")
      ->check(CLI::Range(1LL, kMaxRequests));
  app->add_option("--duration", raw->duration_s, "stop issuing after S seconds (at most 600)");
  app->add_option("--max-time", raw->max_time_s,
                  "cancel what is still running after S seconds (default duration + timeout, at "
                  "most 900)");
  app->add_option("--timeout", o->timeout_s, "deadline of each call [s]")->default_str("60");
  app->add_option("--submap", o->submap, "sub-map to send (.pcd/.ply/.las), in its own frame");
  app->add_option("--points", raw->points,
                  "N[,N...]: each call sends the N points of the sub-map nearest (in x, y) to its "
                  "centroid, cycling through the sizes; without --submap a structured scene (not "
                  "the server's map) is generated per size");
  app->add_option("--mix", raw->mix,
                  "align=A,localize=L: share of each call kind (default align=1); a deterministic "
                  "interleave");
  app->add_option("--localize-scans", o->localize_scans,
                  "scans a Localize session splits its sub-map into")
      ->check(CLI::Range(1, 64))
      ->default_str("2");
  app->add_option("--preset", o->preset, "per-call preset (must match the map's; default: it)");
  app->add_option("--voxel-size", raw->voxel_size, "per-call voxel size [m] (default: the map's)");
  app->add_option("--grid", o->grid_mode,
                  "per-call cross-view search: auto, only (the grid alone, descriptor stages "
                  "skipped) or off (default: the preset's)")
      ->check(CLI::IsMember({"auto", "only", "off"}));
  app->add_option("--truth", raw->truth,
                  "FILE: JSON [16 numbers] or {\"T_map_submap\": [16]}; counts the answers within "
                  "--tolerance of it");
  app->add_option("--tolerance", raw->tolerance,
                  "T,R: translation [m], rotation [deg] for --truth (default 1,5)");
  app->add_option("--wait-ready", o->wait_ready_s,
                  "wait up to S seconds for health SERVING and the map READY")
      ->check(CLI::Range(0.0, kMaxRunTimeS))
      ->default_str("0");
  app->add_option("--seed", raw->seed, "seed of the generated scenes")
      ->check(CLI::Range(0LL, std::numeric_limits<long long>::max()))
      ->default_str("1");
  app->add_option("--json", o->json_path, "FILE: also write the report as JSON");
  app->add_option("--ca", o->connection.ca, "PEM CA of the server's certificate (TLS)");
  app->add_flag("--tls", o->connection.tls, "TLS with the system's roots");
  app->add_option("--cert", o->connection.cert, "PEM client certificate (mutual TLS, with --key)");
  app->add_option("--key", o->connection.key, "PEM client key");
  app->add_option("--token-file", raw->token_file,
                  "bearer token (the file's first line) sent with every call; default "
                  "$MAPALIGN_TOKEN_FILE");
  app->add_flag("--quiet", o->quiet, "no report on stdout (with --json)");
}

// The bounds of the run from the flags CLI11 left raw: requests, duration, time caps, voxel.
absl::Status ApplyBounds(const CLI::App& app, const RawFlags& raw, RunOptions* o) {
  const auto given = [&app](const char* flag) { return app.count(flag) > 0; };
  if (given("--duration") && !(raw.duration_s > 0 && raw.duration_s <= kMaxDurationS)) {
    return absl::InvalidArgumentError(
        absl::StrCat("--duration must be in (0, ", kMaxDurationS, "]"));
  }
  if (given("--max-time") && !(raw.max_time_s > 0 && raw.max_time_s <= kMaxRunTimeS)) {
    return absl::InvalidArgumentError(
        absl::StrCat("--max-time must be in (0, ", kMaxRunTimeS, "]"));
  }
  if (!(o->timeout_s > 0 && o->timeout_s <= kMaxRunTimeS)) {
    return absl::InvalidArgumentError(absl::StrCat("--timeout must be in (0, ", kMaxRunTimeS, "]"));
  }
  if (given("--voxel-size") && !(raw.voxel_size > 0)) {
    return absl::InvalidArgumentError("--voxel-size must be > 0");
  }
  o->requests = given("--requests") ? raw.requests : (given("--duration") ? 0 : 100);
  o->duration_s = raw.duration_s;
  o->max_time_s = given("--max-time")
                      ? raw.max_time_s
                      : std::min(kMaxRunTimeS, (o->duration_s > 0 ? o->duration_s : kMaxDurationS) +
                                                   o->timeout_s);
  o->voxel_size = raw.voxel_size;
  o->seed = static_cast<std::uint64_t>(raw.seed);
  if (o->quiet && o->json_path.empty()) {
    return absl::InvalidArgumentError("--quiet needs --json (or there is no report)");
  }
  return absl::OkStatus();
}

// What is sent and how answers are judged: --points, --mix, --truth, --tolerance.
absl::Status ApplyPayload(const CLI::App& app, const RawFlags& raw, RunOptions* o) {
  const auto given = [&app](const char* flag) { return app.count(flag) > 0; };
  if (!raw.points.empty()) {
    for (absl::string_view part : absl::StrSplit(raw.points, ',')) {
      long long n = 0;
      if (!absl::SimpleAtoi(part, &n) || n < 100 || n > static_cast<long long>(kMaxPoints)) {
        return absl::InvalidArgumentError(absl::StrCat("--points: expected sizes in [100, ",
                                                       kMaxPoints, "], got '", raw.points, "'"));
      }
      o->points.push_back(static_cast<std::size_t>(n));
    }
  }
  if (o->submap.empty() && o->points.empty()) {
    return absl::InvalidArgumentError("give --submap FILE and/or --points N");
  }
  if (given("--mix")) {
    if (absl::Status s = ParseMix(raw.mix, &o->localize_share); !s.ok()) return s;
  }
  if (given("--truth")) {
    auto T = ReadTruth(raw.truth);
    if (!T.ok()) return T.status();
    o->truth = *T;
  }
  if (given("--tolerance")) {
    const std::vector<std::string> parts = absl::StrSplit(raw.tolerance, ',');
    if (parts.size() != 2 || !absl::SimpleAtod(parts[0], &o->tol_translation) ||
        !absl::SimpleAtod(parts[1], &o->tol_rotation_deg) || !(o->tol_translation > 0) ||
        !(o->tol_rotation_deg > 0)) {
      return absl::InvalidArgumentError("--tolerance: expected T,R (metres, degrees), both > 0");
    }
  }
  return absl::OkStatus();
}

// The token (--token-file, else $MAPALIGN_TOKEN_FILE) and the loopback-only rule.
absl::Status ApplyConnection(const CLI::App& app, const RawFlags& raw, RunOptions* o) {
  std::optional<std::string> token_file;
  if (app.count("--token-file") > 0) token_file = raw.token_file;
  if (!token_file) token_file = tools::EnvValue("MAPALIGN_TOKEN_FILE");
  if (token_file) {
    auto token = net::ReadTokenFile(*token_file);
    if (!token.ok())
      return absl::InvalidArgumentError(absl::StrCat("--token-file: ", token.status().message()));
    o->connection.token = std::move(*token);
  }
  if (!o->allow_remote && !IsLoopbackTarget(o->server)) {
    return absl::InvalidArgumentError(
        absl::StrCat("--server ", o->server,
                     " is not a loopback address (127.0.0.0/8, localhost, [::1]); load runs only "
                     "go to a server on this machine unless --allow-remote is given"));
  }
  return absl::OkStatus();
}

}  // namespace

std::string HelpText() {
  CLI::App app("", "mapalign-load");
  RunOptions o;
  RawFlags raw;
  Declare(&app, &o, &raw);
  return app.help();
}

absl::StatusOr<RunOptions> ParseFlags(int argc, char** argv, tools::CliRequest* request) {
  RunOptions o;
  o.server = tools::EnvValue("MAPALIGN_SERVER").value_or(o.server);
  RawFlags raw;
  CLI::App app("", "mapalign-load");
  Declare(&app, &o, &raw);
  auto parsed = tools::ParseWithCli(&app, argc, argv);
  if (!parsed.ok()) return parsed.status();
  *request = *parsed;
  if (*request != tools::CliRequest::kRun) return o;
  for (const auto apply : {ApplyBounds, ApplyPayload, ApplyConnection}) {
    if (absl::Status s = apply(app, raw, &o); !s.ok()) return s;
  }
  return o;
}

}  // namespace mapalign::load
