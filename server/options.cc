#include "server/options.h"

#include <grpc/grpc.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <climits>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <exception>
#include <set>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "absl/strings/string_view.h"
#include "core/util/version.h"
#include "tools/common/cli.h"

namespace mapalign::server {
namespace {

// INVALID_ARGUMENT "--flag: why".
absl::Status Bad(absl::string_view flag, absl::string_view why) {
  return absl::InvalidArgumentError(absl::StrCat("--", flag, ": ", why));
}

// HOST:PORT with a non-empty host and a port in [0, 65535].
bool ValidHostPort(const std::string& s) {
  const auto colon = s.rfind(':');
  if (colon == std::string::npos || colon == 0 || colon + 1 == s.size()) return false;
  int port = 0;
  return absl::SimpleAtoi(s.substr(colon + 1), &port) && port >= 0 && port <= 65535;
}

// --fusion-maps: '*' (all), 'none', or comma-separated map ids ([A-Za-z0-9._-]{1,64}) into
// `all` and `ids`; false for anything else.
bool ParseFusionMaps(const std::string& v, bool* all, std::set<std::string>* ids) {
  ids->clear();
  *all = v == "*";
  if (v == "*" || v == "none") return true;
  for (absl::string_view id : absl::StrSplit(v, ',')) {
    const bool valid = !id.empty() && id.size() <= 64 &&
                       id.find_first_not_of(
                           "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz"
                           "0123456789._-") == absl::string_view::npos;
    if (!valid) return false;
    ids->emplace(id);
  }
  return true;
}

// The validators below return why a value is refused (empty: accepted); CLI11 prefixes the flag
// ("--workers: ..."). The number validators rewrite the value they read in plain decimal: CLI11
// converts the text a validator leaves, and its strtoll (base 0) would read "010" as octal, and
// strtold rejects the spaces absl accepts.

// Integers in [lo, hi], base 10 (absl::SimpleAtoi).
CLI::Validator IntIn(long long lo, long long hi) {
  return CLI::Validator(
      [lo, hi](std::string& v) -> std::string {
        long long x = 0;
        if (!absl::SimpleAtoi(v, &x) || x < lo || x > hi) {
          return absl::StrCat("expected an integer in [", lo, ", ", hi, "], got '", v, "'");
        }
        v = absl::StrCat(x);
        return "";
      },
      absl::StrCat("[", lo, " - ", hi, "]"));
}

// Finite numbers >= 0 (absl::SimpleAtod) for which `ok` holds, else `why`. 17 significant digits
// make strtold (CLI11's conversion) read back the same double.
CLI::Validator Number(std::string desc = "NONNEGATIVE", bool (*ok)(double) = nullptr,
                      const char* why = "") {
  return CLI::Validator(
      [ok, why](std::string& v) -> std::string {
        double x = 0;
        if (!absl::SimpleAtod(v, &x) || !std::isfinite(x) || x < 0) {
          return absl::StrCat("expected a non-negative number, got '", v, "'");
        }
        if (ok != nullptr && !ok(x)) return why;
        char text[32];
        std::snprintf(text, sizeof(text), "%.17g", x);
        v = text;
        return "";
      },
      std::move(desc));
}

// Numbers > 0.
CLI::Validator Positive() {
  return Number(
      "POSITIVE", [](double x) { return x > 0; }, "must be > 0");
}

// A value `valid` accepts, else `why` followed by the value in quotes.
CLI::Validator Rule(bool (*valid)(const std::string&), const char* why) {
  return CLI::Validator(
      [valid, why](std::string& v) -> std::string {
        return valid(v) ? "" : absl::StrCat(why, " '", v, "'");
      },
      "");
}

// HOST:PORT, or empty (none).
bool IsHostPortOrEmpty(const std::string& v) { return v.empty() || ValidHostPort(v); }

// ID=PATH, both non-empty.
bool IsMapSpec(const std::string& v) {
  const auto eq = v.find('=');
  return eq != std::string::npos && eq != 0 && eq + 1 != v.size();
}

// ID=HOST:PORT with a non-empty ID.
bool IsFusionOwner(const std::string& v) {
  const auto eq = v.find('=');
  return eq != std::string::npos && eq != 0 && ValidHostPort(v.substr(eq + 1));
}

// A --fusion-maps value (ParseFusionMaps).
bool IsFusionMaps(const std::string& v) {
  bool all = false;
  std::set<std::string> ids;
  return ParseFusionMaps(v, &all, &ids);
}

// A --units value: metres (metres, meters, m) or feet (feet, ft).
bool IsUnit(const std::string& v) {
  return v == "feet" || v == "ft" || v == "metres" || v == "meters" || v == "m";
}

// An spdlog level name.
bool IsLogLevel(const std::string& v) {
  static const std::set<std::string> kLevels = {"trace", "debug", "info", "warn", "error", "off"};
  return kLevels.count(v) > 0;
}

// The flags kept as text while parsing: converted, or checked together, afterwards.
struct RawFlags {
  std::vector<std::string> maps;           ///< --map ID=PATH, in the order given
  std::vector<std::string> fusion_owners;  ///< --fusion-owner ID=HOST:PORT, in the order given
  std::string units = "metres";
  std::string fusion_maps = "*";
  bool grace_given = false;  ///< --max-connection-age-grace-s was given
};

// A repeatable flag: every occurrence adds one value (the others keep the last one).
CLI::Option* Repeatable(CLI::Option* opt) {
  return opt->multi_option_policy(CLI::MultiOptionPolicy::TakeAll)
      ->expected(1)
      ->allow_extra_args(false)
      ->default_str("");
}

// The address, process and worker flags (the help's first group).
void DeclareService(CLI::App* app, ServerOptions* o) {
  app->set_help_flag("-h,--help", "print this text and exit");
  app->set_version_flag("--version", VersionLine("mapalign-server"),
                        "print the version and commit and exit");
  app->add_option("--listen", o->listen, "gRPC address; port 0: any free port (see --port-file)")
      ->type_name("HOST:PORT")
      ->check(Rule(ValidHostPort, "expected HOST:PORT, got"));
  app->add_option("--health-listen", o->health_listen,
                  "plaintext listener with only grpc.health.v1, for Kubernetes' gRPC probes when "
                  "the main port uses TLS; default: none")
      ->type_name("HOST:PORT")
      ->check(Rule(ValidHostPort, "expected HOST:PORT, got"));
  app->add_option("--metrics", o->metrics, "Prometheus /metrics exposer; default: none")
      ->type_name("HOST:PORT")
      ->check(Rule(IsHostPortOrEmpty, "expected HOST:PORT, got"));
  app->add_option("--port-file", o->port_file, "write the bound port there once listening")
      ->type_name("FILE");
  app->add_option("--workers", o->workers, "alignments running at once")
      ->type_name("N")
      ->transform(IntIn(1, 256));
  app->add_option("--max-queue", o->max_queue,
                  "alignments waiting for a worker; more: RESOURCE_EXHAUSTED")
      ->type_name("N")
      ->transform(IntIn(0, 100000));
  app->add_option("--threads", o->threads, "OpenMP threads per alignment; 0: all cores")
      ->type_name("N")
      ->transform(IntIn(0, 1024));
  app->add_option("--shutdown-grace", o->shutdown_grace_s,
                  "seconds in-flight RPCs get on SIGINT/SIGTERM before they are cancelled")
      ->type_name("S")
      ->transform(Number());
  app->add_option("--log-level", o->log_level, "trace, debug, info, warn, error or off")
      ->type_name("LEVEL")
      ->check(Rule(IsLogLevel, "unknown level"));
}

// The maps loaded at start and how maps are indexed.
void DeclareMaps(CLI::App* app, ServerOptions* o, RawFlags* raw) {
  const std::string group = "Maps and their index";
  Repeatable(app->add_option("--map", raw->maps,
                             "map to load at start (repeatable); health is NOT_SERVING until "
                             "every one is READY; one that fails to load ends the server (exit "
                             "1) unless --keep-serving-on-map-failure is given"))
      ->type_name("ID=PATH")
      ->check(Rule(IsMapSpec, "expected ID=PATH, got"))
      ->group(group);
  app->add_flag("--keep-serving-on-map-failure", o->keep_serving_on_map_failure,
                "a --map that fails to load stays FAILED (GetMapInfo says why) and health "
                "ignores it")
      ->disable_flag_override()
      ->group(group);
  app->add_option("--cache-dir", o->cache_dir,
                  "map index cache (content hash + feature parameters) and fused map snapshots; "
                  "default: none")
      ->type_name("DIR")
      ->group(group);
  app->add_option("--preset", o->preset, "preset the maps are indexed with")
      ->type_name("NAME")
      ->group(group);
  app->add_option("--voxel-size", o->voxel_size,
                  "working voxel size [m]; default: chosen for each map from its median point "
                  "spacing (README, Presets)")
      ->type_name("M")
      ->transform(Positive())
      ->default_str("")
      ->group(group);
  app->add_option("--descriptor-radius", o->descriptor_radius,
                  "descriptor support radius [m]; 0: 5 x the voxel size")
      ->type_name("M")
      ->transform(Number())
      ->group(group);
  app->add_option("--units", raw->units, "unit of LAS map files (also meters, m, ft)")
      ->type_name("metres|feet")
      ->check(Rule(IsUnit, "expected metres or feet, got"))
      ->group(group);
}

// The fused OctoMaps (FusionService) and which replica writes each.
void DeclareFusion(CLI::App* app, ServerOptions* o, RawFlags* raw) {
  const std::string group = "Fused OctoMap (FusionService)";
  app->add_option("--fusion-resolution", o->fusion_resolution, "voxel edge of the fused maps [m]")
      ->type_name("M")
      ->transform(Number(
          "[0.01 - 10]", [](double x) { return x >= 0.01 && x <= 10.0; },
          "must be in [0.01, 10] m"))
      ->group(group);
  app->add_option("--fusion-min-confidence", o->fusion_min_confidence,
                  "Localize scans are fused while the session's best placement has at least this "
                  "probability (docs/evaluation.md, Calibration; above 1: never)")
      ->type_name("C")
      ->transform(Number())
      ->group(group);
  app->add_option("--fusion-snapshot-interval", o->fusion_snapshot_interval_s,
                  "changed fused maps are saved to --cache-dir every S seconds; 0: at shutdown "
                  "only")
      ->type_name("S")
      ->transform(Number())
      ->group(group);
  app->add_option("--fusion-maps", raw->fusion_maps,
                  "maps whose fused map this replica writes: ids separated by commas, * (all) or "
                  "none; several replicas: exactly one owner per map (docs/deployment.md)")
      ->type_name("ID,...|*|none")
      ->check(Rule(IsFusionMaps,
                   "expected *, none or map ids ([A-Za-z0-9._-]{1,64}) separated by commas, got"))
      ->group(group);
  Repeatable(app->add_option("--fusion-owner", raw->fusion_owners,
                             "address of the replica that owns map ID's fused map (repeatable; "
                             "sent in NOT_FUSION_OWNER's ErrorInfo metadata \"owner\")"))
      ->type_name("ID=HOST:PORT")
      ->check(Rule(IsFusionOwner, "expected ID=HOST:PORT, got"))
      ->group(group);
}

// TLS, tokens and where LoadMap may read.
void DeclareSecurity(CLI::App* app, ServerOptions* o) {
  const std::string group = "Security (TLS and --tokens are required unless --insecure is given)";
  app->add_option("--tls-cert", o->tls_cert, "PEM server certificate chain")
      ->type_name("FILE")
      ->group(group);
  app->add_option("--tls-key", o->tls_key, "PEM private key of the certificate")
      ->type_name("FILE")
      ->group(group);
  app->add_option("--tls-client-ca", o->tls_client_ca,
                  "PEM CA bundle: clients must present a certificate it signed (mTLS)")
      ->type_name("FILE")
      ->group(group);
  app->add_option("--tokens", o->tokens_file,
                  "bearer tokens, one 'TOKEN ROBOT_ID robot|operator' a line ('#' comments)")
      ->type_name("FILE")
      ->group(group);
  app->add_flag("--insecure", o->insecure,
                "allow plaintext and/or no tokens (loopback tests, demos); warns at start")
      ->disable_flag_override()
      ->group(group);
  app->add_option("--map-root", o->map_root,
                  "LoadMap paths must lie under DIR (symlinks resolved); default: any")
      ->type_name("DIR")
      ->group(group);
}

// Hostile-input limits: sizes, counts and times per request, and slots at once.
void DeclareLimits(CLI::App* app, ServerOptions* o) {
  const std::string group = "Limits (per request unless said otherwise)";
  const auto add = [&](const char* name, auto* value, const char* type, CLI::Validator rule,
                       const char* help) {
    app->add_option(name, *value, help)->type_name(type)->transform(std::move(rule))->group(group);
  };
  add("--max-points", &o->max_points, "N", IntIn(1, 1LL << 40),
      "points per sub-map (Align, Localize)");
  add("--max-map-points", &o->max_map_points, "N", IntIn(1, 1LL << 40),
      "points per map (UploadMap, LoadMap, --map)");
  add("--max-bytes", &o->max_message_bytes, "N", IntIn(4096, 1LL << 30),
      "gRPC receive limit per message [bytes]");
  add("--max-chunks", &o->max_chunks, "N", IntIn(1, 1LL << 32),
      "messages per Align/UploadMap stream");
  add("--max-stream-seconds", &o->max_stream_s, "S", Positive(),
      "receive phase of an Align/UploadMap stream");
  add("--max-session-seconds", &o->max_session_s, "S", Positive(), "length of a Localize session");
  add("--idle-timeout", &o->idle_timeout_s, "S", Positive(),
      "a stream with no message from the client for S seconds ends");
  add("--max-streams", &o->max_streams, "N", IntIn(1, 100000),
      "Align/UploadMap streams receiving at once");
  add("--max-sessions", &o->max_sessions, "N", IntIn(1, 100000), "Localize sessions at once");
  add("--max-uploads", &o->max_uploads, "N", IntIn(1, 1000), "UploadMap streams at once");
  add("--max-coordinate", &o->max_abs_coordinate, "M", Positive(),
      "largest |x|, |y|, |z| of a received or loaded point after recentring [m]");
  add("--max-map-file-bytes", &o->max_map_file_bytes, "N", IntIn(1, 1LL << 50),
      "largest map file LoadMap and --map read");
  add("--busy-retry-delay", &o->busy_retry_delay_s, "S",
      Number(
          "[0 - 3600]", [](double x) { return x <= 3600; }, "must be at most 3600 s"),
      "RetryInfo delay sent with \"busy, retry later\" RESOURCE_EXHAUSTED (full queue, stream or "
      "session slots, fusion pool)");
}

// gRPC keepalive and connection age (docs/deployment.md, Connections).
void DeclareConnections(CLI::App* app, ServerOptions* o) {
  const std::string group = "Connections (docs/deployment.md, Connections)";
  const auto add = [&](const char* name, auto* value, const char* type, CLI::Validator rule,
                       const char* help) {
    return app->add_option(name, *value, help)
        ->type_name(type)
        ->transform(std::move(rule))
        ->group(group);
  };
  add("--keepalive-time-s", &o->keepalive_time_s, "S", Number(),
      "ping a connection idle for S seconds; 0: never");
  add("--keepalive-timeout-s", &o->keepalive_timeout_s, "S", Positive(),
      "close a connection whose ping is unanswered for S seconds");
  add("--keepalive-min-ping-interval-s", &o->keepalive_min_ping_interval_s, "S", Number(),
      "client pings closer than S seconds apart are strikes (RobotClient pings every 30 s)");
  add("--keepalive-max-ping-strikes", &o->keepalive_max_ping_strikes, "N", IntIn(0, 1000),
      "strikes before GOAWAY too_many_pings; 0: no limit");
  add("--max-connection-age-s", &o->max_connection_age_s, "S", Number(),
      "GOAWAY after S seconds (+-10% jitter): new calls reconnect and are re-balanced, so added "
      "replicas get traffic; 0: never");
  add("--max-connection-age-grace-s", &o->max_connection_age_grace_s, "S", Number(),
      "calls open at that GOAWAY may run S seconds more, then end with UNAVAILABLE (WatchOctoMap "
      "streams too); default: the larger of --max-session-seconds and --max-stream-seconds, so "
      "the age cuts no call short")
      ->default_str("");
}

// `text` with line breaks between words so that no line is longer than `width`: CLI11 prints a
// description as it is, indenting each new line to the description column.
std::string Wrap(const std::string& text, std::size_t width) {
  std::string out;
  std::size_t line = 0;
  for (absl::string_view word : absl::StrSplit(text, ' ', absl::SkipEmpty())) {
    if (line > 0 && line + 1 + word.size() > width) {
      out += '\n';
      line = 0;
    } else if (line > 0) {
      out += ' ';
      ++line;
    }
    absl::StrAppend(&out, word);
    line += word.size();
  }
  return out;
}

// Every flag of mapalign-server, bound to `o` (defaults: ServerOptions's) and `raw`, with its
// help text, the rule its values must follow, an example and the exit codes.
void Declare(CLI::App* app, ServerOptions* o, RawFlags* raw) {
  app->name("mapalign-server");
  app->description(
      Wrap("The ground station's registration service: keeps maps indexed and answers Align, "
           "Localize and the fused-map RPCs over gRPC (proto/mapalign/v1/mapalign.proto).",
           98));
  app->footer(
      "Example:\n"
      "  mapalign-server --listen 0.0.0.0:50051 --map site=/data/uav.ply \\\n"
      "    --cache-dir /var/cache/mapalign --tls-cert server.pem --tls-key server.key \\\n"
      "    --tokens /etc/mapalign/tokens\n"
      "  mapalign-server --insecure --listen 127.0.0.1:0 --port-file port --map site=map.pcd\n"
      "    (plaintext without tokens: loopback tests and demos only)\n\n"
      "Exit codes: 0 stopped by SIGINT/SIGTERM (also --help and --version); 2 bad flags or input\n"
      "(a bad value, a missing --map file, an unreadable or malformed TLS or token file); 1 any\n"
      "other failure (cannot listen; a --map that fails to load, unless\n"
      "--keep-serving-on-map-failure is given).");
  // The project's conventions (the last of a repeated flag counts; Repeatable ones keep every
  // value; unknown flags named by ParseWithCli), and the defaults shown in the help.
  tools::ApplyCliConventions(app);
  app->option_defaults()->always_capture_default();
  DeclareService(app, o);
  DeclareMaps(app, o, raw);
  DeclareFusion(app, o, raw);
  DeclareSecurity(app, o);
  DeclareLimits(app, o);
  DeclareConnections(app, o);
  for (CLI::Option* opt : app->get_options()) opt->description(Wrap(opt->get_description(), 68));
}

// Parses argv into `o` and `raw`; `help` is set for -h/--help (whatever else is wrong).
absl::Status RunCli(int argc, const char* const* argv, ServerOptions* o, RawFlags* raw, bool* help,
                    bool* version) {
  CLI::App app;
  Declare(&app, o, raw);
  auto request = tools::ParseWithCli(&app, argc, argv);
  if (!request.ok()) return request.status();
  *help = *request == tools::CliRequest::kHelp;
  *version = *request == tools::CliRequest::kVersion;
  raw->grace_given = app.count("--max-connection-age-grace-s") > 0;
  return absl::OkStatus();
}

// The flags kept as text into `o`, and the connection age's grace when not given. Errors:
// INVALID_ARGUMENT for a map id given twice.
absl::Status ApplyRawFlags(const RawFlags& raw, ServerOptions* o) {
  std::set<std::string> ids;
  for (const std::string& spec : raw.maps) {
    const auto eq = spec.find('=');  // IsMapSpec: there is one
    MapSpec m{spec.substr(0, eq), spec.substr(eq + 1)};
    if (!ids.insert(m.id).second) return Bad("map", absl::StrCat("duplicate map id '", m.id, "'"));
    o->maps.push_back(std::move(m));
  }
  for (const std::string& owner : raw.fusion_owners) {
    const auto eq = owner.find('=');  // IsFusionOwner: there is one
    o->fusion_owners[owner.substr(0, eq)] = owner.substr(eq + 1);
  }
  o->units = raw.units == "feet" || raw.units == "ft" ? LengthUnit::kFeet : LengthUnit::kMetres;
  ParseFusionMaps(raw.fusion_maps, &o->fusion_all_maps, &o->fusion_maps);
  // By default the grace covers the longest call the server allows, so the age ends none early.
  if (!raw.grace_given) o->max_connection_age_grace_s = std::max(o->max_session_s, o->max_stream_s);
  return absl::OkStatus();
}

// TLS comes as certificate and key together; the server runs with TLS and tokens, or --insecure.
absl::Status CheckSecurity(const ServerOptions& o) {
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
  return absl::OkStatus();
}

}  // namespace

std::string ServerUsage() {
  CLI::App app;
  ServerOptions o;
  RawFlags raw;
  Declare(&app, &o, &raw);
  return app.help();
}

absl::StatusOr<ServerOptions> ParseServerFlags(int argc, const char* const* argv, bool* help,
                                               bool* version) {
  *help = false;
  bool version_given = false;
  ServerOptions o;
  RawFlags raw;
  if (absl::Status s = RunCli(argc, argv, &o, &raw, help, &version_given); !s.ok()) return s;
  if (version != nullptr) *version = version_given;
  if (*help || version_given) return ServerOptions();
  if (absl::Status s = ApplyRawFlags(raw, &o); !s.ok()) return s;
  if (absl::Status s = CheckSecurity(o); !s.ok()) return s;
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
