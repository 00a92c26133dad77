// mapalign-load: an asynchronous load generator for mapalign-server (gRPC callback API). Keeps
// `--concurrency` Align / Localize calls in flight on one channel until `--requests` calls have
// completed or `--duration` has passed, then prints (and with --json writes) count, requests/s,
// latency (fastest, slowest, average, p50, p90, p99) and a count per status code.
//
// Safety: only loopback targets unless --allow-remote; requests, duration, concurrency and the
// whole run's wall time are capped, and calls still running at the cap are cancelled.
#include <arpa/inet.h>
#include <grpcpp/create_channel.h>
#include <grpcpp/grpcpp.h>
#include <pcl/console/print.h>

#include <algorithm>
#include <atomic>
#include <cctype>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <map>
#include <memory>
#include <mutex>
#include <nlohmann/json.hpp>
#include <numeric>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "client/robot_client.h"
#include "core/cloud/io.h"
#include "core/eval/metrics.h"
#include "core/sim/scene.h"
#include "core/util/file.h"
#include "core/util/version.h"
#include "net/token.h"
#include "proto/convert.h"
#include "tools/common/args.h"

namespace mapalign::load {
namespace {

using Clock = std::chrono::steady_clock;

constexpr int kExitOk = 0;
constexpr int kExitInternal = 1;
constexpr int kExitBadInput = 2;
constexpr int kExitServer = 3;

// Hard caps: a load run on this workplace must stop by itself.
constexpr long long kMaxRequests = 100000;
constexpr double kMaxDurationS = 600.0;
constexpr long long kMaxConcurrency = 256;
constexpr double kMaxRunTimeS = 900.0;  // whole run, including draining in-flight calls
constexpr std::size_t kMaxPoints = 2000000;
// A Localize scan travels in one message; stay well under the server's default 4 MiB limit.
constexpr std::size_t kMaxScanBytes = 3 << 20;

constexpr char kUsage[] =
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

// ---------------------------------------------------------------------------------------------
// Flags

enum class Method { kAlign = 0, kLocalize = 1 };
const char* MethodName(Method m) { return m == Method::kAlign ? "align" : "localize"; }

struct RunOptions {
  std::string server = "127.0.0.1:50051";
  bool allow_remote = false;
  std::string map_id;
  int concurrency = 4;
  long long requests = 0;  // 0: bounded by duration only (still capped)
  double duration_s = 0.0;
  double max_time_s = 0.0;
  double timeout_s = 60.0;
  std::string submap;
  std::vector<std::size_t> points;
  double localize_share = 0.0;
  int localize_scans = 2;
  std::string preset;
  double voxel_size = 0.0;
  std::optional<Eigen::Isometry3d> truth;
  double tol_translation = 1.0;
  double tol_rotation_deg = 5.0;
  double wait_ready_s = 0.0;
  std::uint64_t seed = 1;
  std::string json_path;
  bool quiet = false;
  client::RobotClientOptions connection;  // TLS files and token
};

// True when `target` (HOST:PORT, [V6]:PORT, optional ipv4:/ipv6:/dns:/// scheme, or unix:PATH)
// names this machine's loopback.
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

// ---------------------------------------------------------------------------------------------
// Payloads: every message a call sends is built once and shared read-only between calls.

struct Payload {
  std::size_t points = 0;
  Eigen::Vector3d offset = Eigen::Vector3d::Zero();  // LoadCloud's recentring of the file
  std::vector<v1::AlignRequest> align;               // header, then chunks
  std::vector<v1::LocalizeRequest> scans;            // one message per scan (identity odometry)
};

// The `n` points of `cloud` nearest (in x, y) to its centroid, in their original order.
absl::StatusOr<CloudPtr> Crop(const Cloud& cloud, std::size_t n) {
  if (n > cloud.size()) {
    return absl::InvalidArgumentError(
        absl::StrCat("--points ", n, " exceeds the sub-map's ", cloud.size(), " points"));
  }
  Eigen::Vector2d c = Eigen::Vector2d::Zero();
  for (const PointT& p : cloud) c += Eigen::Vector2d(p.x, p.y);
  c /= static_cast<double>(cloud.size());
  std::vector<std::pair<double, std::size_t>> d(cloud.size());
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    d[i] = {(Eigen::Vector2d(cloud[i].x, cloud[i].y) - c).squaredNorm(), i};
  }
  std::nth_element(d.begin(), d.begin() + static_cast<std::ptrdiff_t>(n - 1), d.end());
  std::vector<std::size_t> keep(n);
  for (std::size_t i = 0; i < n; ++i) keep[i] = d[i].second;
  std::sort(keep.begin(), keep.end());
  auto out = std::make_shared<Cloud>();
  out->reserve(n);
  for (std::size_t i : keep) out->push_back(cloud[i]);
  out->width = static_cast<std::uint32_t>(n);
  out->height = 1;
  return out;
}

// A structured scene with at least `n` points, cropped to `n` (ground step chosen so that the
// ground alone gives ~2n points on a 40 m site).
absl::StatusOr<CloudPtr> Generate(std::size_t n, std::uint64_t seed) {
  SceneParams p;
  p.extent = 40.0;
  p.objects = 40;
  p.layout_seed = seed;
  p.noise_seed = seed + 1;
  p.spacing = p.extent / std::sqrt(2.0 * static_cast<double>(n));
  auto cloud = MakeStructuredScene(p);
  if (!cloud.ok()) return cloud.status();
  while ((*cloud)->size() < n) {  // rare: thin scenes; halve the step once more
    p.spacing *= 0.7;
    cloud = MakeStructuredScene(p);
    if (!cloud.ok()) return cloud.status();
  }
  return Crop(**cloud, n);
}

Payload MakePayload(const Cloud& cloud, const Eigen::Vector3d& offset, const RunOptions& o) {
  Payload pl;
  pl.points = cloud.size();
  pl.offset = offset;
  v1::AlignParams params;
  params.set_preset(o.preset);
  params.set_voxel_size(o.voxel_size);
  v1::AlignRequest header;
  header.mutable_header()->set_map_id(o.map_id);
  *header.mutable_header()->mutable_params() = params;
  *header.mutable_header()->mutable_cloud() = wire::MakeCloudHeader(cloud);
  pl.align.push_back(std::move(header));
  wire::ForEachChunk(cloud, wire::kDefaultChunkPoints, [&](std::string&& bytes) {
    v1::AlignRequest chunk;
    chunk.mutable_chunk()->set_points(std::move(bytes));
    pl.align.push_back(std::move(chunk));
    return true;
  });
  const std::size_t by_bytes =
      (cloud.size() * wire::kBytesPerPoint + kMaxScanBytes - 1) / kMaxScanBytes;
  const std::size_t k = std::min(cloud.size(), std::max<std::size_t>(o.localize_scans, by_bytes));
  for (std::size_t i = 0; i < k; ++i) {
    const std::size_t begin = cloud.size() * i / k, end = cloud.size() * (i + 1) / k;
    Cloud part;
    part.reserve(end - begin);
    for (std::size_t j = begin; j < end; ++j) part.push_back(cloud[j]);
    part.width = static_cast<std::uint32_t>(part.size());
    part.height = 1;
    v1::LocalizeRequest req;
    auto* s = req.mutable_scan();
    s->set_seq(i);
    s->set_stamp(static_cast<double>(i));
    wire::PoseToProto(Eigen::Isometry3d::Identity(), s->mutable_t_odom_scan());
    *s->mutable_cloud() = wire::MakeCloudHeader(part);
    wire::AppendPointBytes(part, 0, part.size(), s->mutable_points());
    pl.scans.push_back(std::move(req));
  }
  return pl;
}

absl::StatusOr<std::vector<Payload>> MakePayloads(const RunOptions& o) {
  std::vector<Payload> out;
  if (!o.submap.empty()) {
    auto sub = LoadCloud(o.submap);
    if (!sub.ok()) return sub.status();
    if (sub->cloud->size() > kMaxPoints) {
      return absl::InvalidArgumentError(absl::StrCat("the sub-map has ", sub->cloud->size(),
                                                     " points (at most ", kMaxPoints, ")"));
    }
    if (o.points.empty()) out.push_back(MakePayload(*sub->cloud, sub->offset, o));
    for (std::size_t n : o.points) {
      auto crop = Crop(*sub->cloud, n);
      if (!crop.ok()) return crop.status();
      out.push_back(MakePayload(**crop, sub->offset, o));
    }
    return out;
  }
  for (std::size_t i = 0; i < o.points.size(); ++i) {
    auto cloud = Generate(o.points[i], o.seed + 17 * i);
    if (!cloud.ok()) return cloud.status();
    out.push_back(MakePayload(**cloud, Eigen::Vector3d::Zero(), o));
  }
  return out;
}

// ---------------------------------------------------------------------------------------------
// The run: a controller keeps `concurrency` reactors in flight; each reports once, in OnDone.

struct Record {
  Method method = Method::kAlign;
  grpc::StatusCode code = grpc::StatusCode::OK;
  double latency_ms = 0.0;
  std::size_t points = 0;
  int hypotheses = 0;             // of the answer (last update for Localize)
  std::optional<bool> correct;    // best hypothesis within tolerance (with --truth)
  double server_queue_ms = -1.0;  // Align only
  double server_align_ms = -1.0;  // pipeline total on the server
  int updates = 0;                // Localize only
  std::string message;            // status message (first few kept)
};

class Controller;

// Shared judgement of an answer's best hypothesis against --truth (poses in the file's frame).
std::optional<bool> Judge(const google::protobuf::RepeatedPtrField<v1::Hypothesis>& hyps,
                          const Payload& pl, const RunOptions& o) {
  if (!o.truth) return std::nullopt;
  if (hyps.empty()) return false;
  auto T = wire::PoseFromProto(hyps[0].t_map_submap());
  if (!T.ok()) return false;
  const Eigen::Isometry3d in_file = *T * Eigen::Translation3d(-pl.offset);
  const PoseError e = ComputePoseError(in_file, *o.truth);
  return IsSuccess(e, o.tol_translation, o.tol_rotation_deg * M_PI / 180.0);
}

class Controller {
 public:
  Controller(const RunOptions& o, v1::AlignmentService::Stub* stub,
             const std::vector<Payload>& payloads)
      : o_(o), stub_(stub), payloads_(payloads) {}

  // Runs to completion (bounded by max_time); returns the records and wall time.
  void Run();

  const std::vector<Record>& records() const { return records_; }
  double wall_s() const { return wall_s_; }
  long long issued() const { return issued_; }
  const std::string& stopped_by() const { return stopped_by_; }

  // Called by reactors.
  void Register(grpc::ClientContext* ctx) {
    std::lock_guard<std::mutex> lock(mu_);
    live_.insert(ctx);
  }
  // A reactor's OnDone: Unregister(its context), delete itself, then Finished(its record). The
  // reactor (and its ClientContext) must be gone before Finished lets Run return, or the main
  // thread tears the channel down under a live context (a gRPC ref-count abort at exit); and it
  // must be out of live_ before deletion, which Run's hard stop walks to cancel calls.
  void Unregister(grpc::ClientContext* ctx) {
    std::lock_guard<std::mutex> lock(mu_);
    live_.erase(ctx);
  }
  void Finished(Record r);

  v1::AlignmentService::Stub* stub() { return stub_; }
  // Deadline and bearer token of one call.
  void Prepare(grpc::ClientContext* ctx, long long index) const {
    ctx->set_deadline(Deadline());
    ctx->AddMetadata("x-request-id", absl::StrCat("load-", index));
    if (!o_.connection.token.empty()) {
      ctx->AddMetadata("authorization", "Bearer " + o_.connection.token);
    }
  }
  const RunOptions& options() const { return o_; }
  std::chrono::system_clock::time_point Deadline() const {
    return std::chrono::system_clock::now() +
           std::chrono::microseconds(static_cast<long long>(o_.timeout_s * 1e6));
  }

 private:
  // Under mu_: the next call to start, or nullopt when the run has issued enough.
  std::optional<long long> TakeNextLocked();
  void Launch(long long index);

  const RunOptions& o_;
  v1::AlignmentService::Stub* stub_;
  const std::vector<Payload>& payloads_;
  std::mutex mu_;
  std::condition_variable cv_;
  std::set<grpc::ClientContext*> live_;
  std::vector<Record> records_;
  long long issued_ = 0;
  int in_flight_ = 0;
  bool stop_issuing_ = false;
  std::string stopped_by_ = "requests";
  Clock::time_point start_;
  double wall_s_ = 0.0;
};

class AlignReactor final : public grpc::ClientWriteReactor<v1::AlignRequest> {
 public:
  AlignReactor(Controller* c, const Payload& pl, long long index) : c_(c), pl_(pl) {
    c->Prepare(&ctx_, index);
  }
  void Start() {
    c_->Register(&ctx_);
    t0_ = Clock::now();
    c_->stub()->async()->Align(&ctx_, &resp_, this);
    WriteNext();
    StartCall();
  }
  void OnWriteDone(bool ok) override {
    // Not ok: the server has already answered (e.g. RESOURCE_EXHAUSTED); OnDone brings the status.
    if (ok && next_ < pl_.align.size()) WriteNext();
  }
  void OnDone(const grpc::Status& s) override {
    Record r;
    r.method = Method::kAlign;
    r.code = s.error_code();
    r.latency_ms = std::chrono::duration<double, std::milli>(Clock::now() - t0_).count();
    r.points = pl_.points;
    r.message = s.error_message();
    if (s.ok()) {
      r.hypotheses = resp_.hypotheses_size();
      r.correct = Judge(resp_.hypotheses(), pl_, c_->options());
      r.server_queue_ms = resp_.queue_ms();
      r.server_align_ms = resp_.timings_ms().total();
    }
    Controller* c = c_;
    c->Unregister(&ctx_);
    delete this;
    c->Finished(std::move(r));
  }

 private:
  void WriteNext() {
    const v1::AlignRequest* m = &pl_.align[next_++];
    if (next_ == pl_.align.size()) {
      StartWriteLast(m, grpc::WriteOptions());
    } else {
      StartWrite(m);
    }
  }
  Controller* c_;
  const Payload& pl_;
  grpc::ClientContext ctx_;
  v1::AlignResponse resp_;
  std::size_t next_ = 0;
  Clock::time_point t0_;
};

class LocalizeReactor final
    : public grpc::ClientBidiReactor<v1::LocalizeRequest, v1::LocalizeResponse> {
 public:
  LocalizeReactor(Controller* c, const Payload& pl, long long index) : c_(c), pl_(pl) {
    c->Prepare(&ctx_, index);
    const std::string id = absl::StrCat("load-", index);
    auto* st = start_.mutable_start();
    st->set_map_id(c->options().map_id);
    st->set_session_id(id);
    st->mutable_params()->set_preset(c->options().preset);
    st->mutable_params()->set_voxel_size(c->options().voxel_size);
  }
  void Start() {
    c_->Register(&ctx_);
    t0_ = Clock::now();
    c_->stub()->async()->Localize(&ctx_, this);
    StartWrite(&start_);
    StartRead(&resp_);
    StartCall();
  }
  void OnWriteDone(bool ok) override {
    if (!ok) return;  // the server ended the session; OnDone brings the status
    if (next_ + 1 < pl_.scans.size()) {
      StartWrite(&pl_.scans[next_++]);
    } else if (next_ < pl_.scans.size()) {
      StartWriteLast(&pl_.scans[next_++], grpc::WriteOptions());
    }
  }
  void OnReadDone(bool ok) override {
    if (!ok) return;
    ++updates_;
    last_hypotheses_ = resp_.hypotheses_size();
    last_correct_ = Judge(resp_.hypotheses(), pl_, c_->options());
    last_align_ms_ = resp_.timings_ms().total();
    StartRead(&resp_);
  }
  void OnDone(const grpc::Status& s) override {
    Record r;
    r.method = Method::kLocalize;
    r.code = s.error_code();
    r.latency_ms = std::chrono::duration<double, std::milli>(Clock::now() - t0_).count();
    r.points = pl_.points;
    r.message = s.error_message();
    r.updates = updates_;
    if (s.ok()) {
      r.hypotheses = last_hypotheses_;
      r.correct = updates_ > 0 ? last_correct_ : std::optional<bool>(false);
      if (!c_->options().truth) r.correct.reset();
      r.server_align_ms = last_align_ms_;
    }
    Controller* c = c_;
    c->Unregister(&ctx_);
    delete this;
    c->Finished(std::move(r));
  }

 private:
  Controller* c_;
  const Payload& pl_;
  grpc::ClientContext ctx_;
  v1::LocalizeRequest start_;
  v1::LocalizeResponse resp_;
  std::size_t next_ = 0;
  int updates_ = 0;
  int last_hypotheses_ = 0;
  std::optional<bool> last_correct_;
  double last_align_ms_ = -1.0;
  Clock::time_point t0_;
};

std::optional<long long> Controller::TakeNextLocked() {
  if (stop_issuing_) return std::nullopt;
  if (o_.requests > 0 && issued_ >= o_.requests) {
    stop_issuing_ = true;
    stopped_by_ = "requests";
    return std::nullopt;
  }
  if (issued_ >= kMaxRequests) {
    stop_issuing_ = true;
    stopped_by_ = "request cap";
    return std::nullopt;
  }
  const double elapsed = std::chrono::duration<double>(Clock::now() - start_).count();
  if (o_.duration_s > 0 && elapsed >= o_.duration_s) {
    stop_issuing_ = true;
    stopped_by_ = "duration";
    return std::nullopt;
  }
  ++in_flight_;
  return issued_++;
}

void Controller::Launch(long long index) {
  // Deterministic interleave: call i is a Localize session when floor((i+1) p) > floor(i p).
  const double p = o_.localize_share;
  const bool localize = std::floor((index + 1) * p) > std::floor(index * p);
  const Payload& pl = payloads_[static_cast<std::size_t>(index) % payloads_.size()];
  if (localize) {
    (new LocalizeReactor(this, pl, index))->Start();
  } else {
    (new AlignReactor(this, pl, index))->Start();
  }
}

void Controller::Finished(Record r) {
  std::optional<long long> next;
  {
    std::lock_guard<std::mutex> lock(mu_);
    records_.push_back(std::move(r));
    --in_flight_;
    next = TakeNextLocked();
    if (in_flight_ == 0) cv_.notify_all();
  }
  // Outside the lock: starting a call may run callbacks inline.
  if (next) Launch(*next);
}

void Controller::Run() {
  start_ = Clock::now();
  std::vector<long long> first;
  {
    std::lock_guard<std::mutex> lock(mu_);
    for (int i = 0; i < o_.concurrency; ++i) {
      auto n = TakeNextLocked();
      if (!n) break;
      first.push_back(*n);
    }
  }
  for (long long i : first) Launch(i);
  const auto hard_stop =
      start_ + std::chrono::microseconds(static_cast<long long>(o_.max_time_s * 1e6));
  const auto duration_end =
      start_ + std::chrono::microseconds(static_cast<long long>(o_.duration_s * 1e6));
  std::unique_lock<std::mutex> lock(mu_);
  bool cancelled = false;
  while (in_flight_ > 0) {
    // Wake at the end of --duration (to stop issuing) and at the hard stop (to cancel).
    auto wake = hard_stop;
    if (o_.duration_s > 0 && !stop_issuing_ && duration_end < wake) wake = duration_end;
    cv_.wait_until(lock, wake, [&] { return in_flight_ == 0; });
    if (in_flight_ == 0) break;
    const auto now = Clock::now();
    if (o_.duration_s > 0 && now >= duration_end && !stop_issuing_) {
      stop_issuing_ = true;
      stopped_by_ = "duration";
    }
    if (now >= hard_stop && !cancelled) {
      stop_issuing_ = true;
      stopped_by_ = "max-time";
      for (grpc::ClientContext* ctx : live_) ctx->TryCancel();
      cancelled = true;
    }
  }
  wall_s_ = std::chrono::duration<double>(Clock::now() - start_).count();
}

// ---------------------------------------------------------------------------------------------
// Report

const char* CodeName(grpc::StatusCode c) {
  switch (c) {
    case grpc::StatusCode::OK:
      return "OK";
    case grpc::StatusCode::CANCELLED:
      return "CANCELLED";
    case grpc::StatusCode::UNKNOWN:
      return "UNKNOWN";
    case grpc::StatusCode::INVALID_ARGUMENT:
      return "INVALID_ARGUMENT";
    case grpc::StatusCode::DEADLINE_EXCEEDED:
      return "DEADLINE_EXCEEDED";
    case grpc::StatusCode::NOT_FOUND:
      return "NOT_FOUND";
    case grpc::StatusCode::ALREADY_EXISTS:
      return "ALREADY_EXISTS";
    case grpc::StatusCode::PERMISSION_DENIED:
      return "PERMISSION_DENIED";
    case grpc::StatusCode::RESOURCE_EXHAUSTED:
      return "RESOURCE_EXHAUSTED";
    case grpc::StatusCode::FAILED_PRECONDITION:
      return "FAILED_PRECONDITION";
    case grpc::StatusCode::ABORTED:
      return "ABORTED";
    case grpc::StatusCode::OUT_OF_RANGE:
      return "OUT_OF_RANGE";
    case grpc::StatusCode::UNIMPLEMENTED:
      return "UNIMPLEMENTED";
    case grpc::StatusCode::INTERNAL:
      return "INTERNAL";
    case grpc::StatusCode::UNAVAILABLE:
      return "UNAVAILABLE";
    case grpc::StatusCode::DATA_LOSS:
      return "DATA_LOSS";
    case grpc::StatusCode::UNAUTHENTICATED:
      return "UNAUTHENTICATED";
    default:
      return "UNRECOGNIZED";
  }
}

// Nearest-rank percentile of sorted values.
double Rank(const std::vector<double>& sorted, double q) {
  if (sorted.empty()) return 0.0;
  const auto k = static_cast<std::size_t>(std::ceil(q * static_cast<double>(sorted.size())));
  return sorted[std::clamp<std::size_t>(k, 1, sorted.size()) - 1];
}

nlohmann::json Latency(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  const double avg = v.empty() ? 0.0 : std::accumulate(v.begin(), v.end(), 0.0) / v.size();
  return {{"fastest", v.empty() ? 0.0 : v.front()},
          {"slowest", v.empty() ? 0.0 : v.back()},
          {"average", avg},
          {"p50", Rank(v, 0.50)},
          {"p90", Rank(v, 0.90)},
          {"p99", Rank(v, 0.99)}};
}

nlohmann::json Group(const std::vector<const Record*>& rs) {
  std::vector<double> lat;
  std::map<std::string, long long> codes;
  for (const Record* r : rs) {
    lat.push_back(r->latency_ms);
    ++codes[CodeName(r->code)];
  }
  return {{"count", rs.size()}, {"latency_ms", Latency(lat)}, {"status_codes", codes}};
}

nlohmann::json Report(const RunOptions& o, const std::vector<Payload>& payloads,
                      const Controller& c) {
  std::vector<const Record*> all, align, localize;
  std::map<std::string, std::vector<const Record*>> by_code;
  std::vector<double> queue, server_ms;
  long long with_hyp = 0, correct = 0, judged = 0;
  nlohmann::json errors = nlohmann::json::object();
  for (const Record& r : c.records()) {
    all.push_back(&r);
    (r.method == Method::kAlign ? align : localize).push_back(&r);
    by_code[CodeName(r.code)].push_back(&r);
    if (r.code == grpc::StatusCode::OK) {
      if (r.hypotheses > 0) ++with_hyp;
      if (r.correct) {
        ++judged;
        if (*r.correct) ++correct;
      }
      if (r.server_queue_ms >= 0) queue.push_back(r.server_queue_ms);
      if (r.server_align_ms >= 0) server_ms.push_back(r.server_align_ms);
    } else if (!errors.contains(CodeName(r.code))) {
      errors[CodeName(r.code)] = r.message;  // the first message of each code
    }
  }
  nlohmann::json j = Group(all);
  std::vector<std::size_t> sizes;
  for (const Payload& p : payloads) sizes.push_back(p.points);
  j["server"] = o.server;
  j["map_id"] = o.map_id;
  j["concurrency"] = o.concurrency;
  j["mix"] = {{"align", 1.0 - o.localize_share}, {"localize", o.localize_share}};
  j["submap_points"] = sizes;
  j["issued"] = c.issued();
  j["stopped_by"] = c.stopped_by();
  j["wall_s"] = c.wall_s();
  j["requests_per_s"] = c.wall_s() > 0 ? static_cast<double>(all.size()) / c.wall_s() : 0.0;
  j["ok"] = by_code.count("OK") ? by_code["OK"].size() : 0;
  j["failed"] = all.size() - j["ok"].get<std::size_t>();
  j["ok_with_hypotheses"] = with_hyp;
  if (o.truth) {
    j["truth"] = {{"judged", judged},
                  {"correct", correct},
                  {"tolerance_m", o.tol_translation},
                  {"tolerance_deg", o.tol_rotation_deg}};
  }
  j["methods"] = {{MethodName(Method::kAlign), Group(align)},
                  {MethodName(Method::kLocalize), Group(localize)}};
  nlohmann::json per_code = nlohmann::json::object();
  for (const auto& [code, rs] : by_code) per_code[code] = Group(rs)["latency_ms"];
  j["latency_ms_by_status"] = per_code;
  j["server_queue_ms"] = Latency(queue);
  j["server_align_ms"] = Latency(server_ms);
  j["first_error"] = errors;
  return j;
}

void PrintLatency(const char* label, const nlohmann::json& l) {
  std::printf("  %-10s fastest %.1f  slowest %.1f  average %.1f  p50 %.1f  p90 %.1f  p99 %.1f ms\n",
              label, l["fastest"].get<double>(), l["slowest"].get<double>(),
              l["average"].get<double>(), l["p50"].get<double>(), l["p90"].get<double>(),
              l["p99"].get<double>());
}

void Print(const nlohmann::json& j) {
  std::string sizes;
  for (const auto& s : j["submap_points"]) sizes += (sizes.empty() ? "" : ",") + s.dump();
  std::printf("mapalign-load: %s map %s, concurrency %d, align %.2f / localize %.2f, %s points\n",
              j["server"].get<std::string>().c_str(), j["map_id"].get<std::string>().c_str(),
              j["concurrency"].get<int>(), j["mix"]["align"].get<double>(),
              j["mix"]["localize"].get<double>(), sizes.c_str());
  std::printf("  count      %lld (issued %lld, stopped by %s) in %.2f s\n",
              j["count"].get<long long>(), j["issued"].get<long long>(),
              j["stopped_by"].get<std::string>().c_str(), j["wall_s"].get<double>());
  std::printf("  requests/s %.2f\n", j["requests_per_s"].get<double>());
  const auto& l = j["latency_ms"];
  std::printf("  fastest    %.1f ms\n  slowest    %.1f ms\n  average    %.1f ms\n",
              l["fastest"].get<double>(), l["slowest"].get<double>(), l["average"].get<double>());
  std::printf("  p50        %.1f ms\n  p90        %.1f ms\n  p99        %.1f ms\n",
              l["p50"].get<double>(), l["p90"].get<double>(), l["p99"].get<double>());
  std::printf("status codes:\n");
  for (const auto& [code, n] : j["status_codes"].items()) {
    std::printf("  %-20s %lld\n", code.c_str(), n.get<long long>());
  }
  std::printf("by status:\n");
  for (const auto& [code, lat] : j["latency_ms_by_status"].items()) {
    PrintLatency(code.c_str(), lat);
  }
  std::printf("by method:\n");
  for (const auto& [m, g] : j["methods"].items()) {
    if (g["count"].get<long long>() == 0) continue;
    std::printf("  %-10s %lld calls\n", m.c_str(), g["count"].get<long long>());
    PrintLatency("", g["latency_ms"]);
  }
  std::printf("answers: %lld OK with a hypothesis", j["ok_with_hypotheses"].get<long long>());
  if (j.contains("truth")) {
    std::printf(", %lld of %lld within %.2f m / %.1f deg of --truth",
                j["truth"]["correct"].get<long long>(), j["truth"]["judged"].get<long long>(),
                j["truth"]["tolerance_m"].get<double>(), j["truth"]["tolerance_deg"].get<double>());
  }
  std::printf("\n");
  for (const auto& [code, msg] : j["first_error"].items()) {
    std::printf("first %s: %s\n", code.c_str(), msg.get<std::string>().c_str());
  }
  std::fflush(stdout);
}

int Fail(const absl::Status& s, int code) {
  std::cerr << "mapalign-load: " << s.message() << " [" << absl::StatusCodeToString(s.code())
            << "]\n";
  return code;
}

// Before the run: what the user can fix (unknown map, missing or refused token) is bad input (2);
// an unreachable, unready or failing server is 3.
int FailPreflight(const absl::Status& s) {
  switch (s.code()) {
    case absl::StatusCode::kInvalidArgument:
    case absl::StatusCode::kNotFound:
    case absl::StatusCode::kUnauthenticated:
    case absl::StatusCode::kPermissionDenied:
      return Fail(s, kExitBadInput);
    default:
      return Fail(s, kExitServer);
  }
}

int Main(int argc, char** argv) {
  pcl::console::setVerbosityLevel(pcl::console::L_ALWAYS);
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--help" || a == "-h") {
      std::cout << kUsage;
      return kExitOk;
    }
    if (a == "--version") {
      std::cout << mapalign::VersionLine("mapalign-load");
      return kExitOk;
    }
  }
  auto o = ParseFlags(argc, argv);
  if (!o.ok()) {
    const int code = Fail(o.status(), kExitBadInput);
    std::cerr << "(mapalign-load --help lists the options)\n";
    return code;
  }
  auto payloads = MakePayloads(*o);
  if (!payloads.ok()) return Fail(payloads.status(), kExitBadInput);

  client::RobotClientOptions copts = o->connection;
  copts.timeout = std::chrono::milliseconds(10000);
  auto created = client::RobotClient::Create(o->server, copts);
  if (!created.ok()) return Fail(created.status(), kExitBadInput);
  client::RobotClient& rc = **created;
  if (o->wait_ready_s > 0) {
    const auto wait = std::chrono::milliseconds(static_cast<long long>(o->wait_ready_s * 1000));
    if (absl::Status s = rc.WaitForServing(wait); !s.ok()) return FailPreflight(s);
    auto info = rc.WaitForMap(o->map_id, wait);
    if (!info.ok()) return FailPreflight(info.status());
  }
  // The map must exist and be READY: a load run against nothing measures nothing.
  auto info = rc.GetMapInfo(o->map_id);
  if (!info.ok()) return FailPreflight(info.status());
  if (info->state() != v1::MAP_STATE_READY) {
    return Fail(absl::FailedPreconditionError(absl::StrCat("map '", o->map_id, "' is not READY")),
                kExitServer);
  }

  // The calls share the RobotClient's channel (plaintext or TLS) through its stub.
  Controller c(*o, &rc.alignment_stub(), *payloads);
  c.Run();
  nlohmann::json j = Report(*o, *payloads, c);
  j["map_points"] = info->input_points();
  if (!o->quiet) Print(j);
  if (!o->json_path.empty()) {
    if (absl::Status s = WriteFileAtomically(o->json_path, j.dump(2) + "\n"); !s.ok()) {
      return Fail(s, kExitInternal);
    }
  }
  return kExitOk;
}

}  // namespace
}  // namespace mapalign::load

int main(int argc, char** argv) {
  try {
    return mapalign::load::Main(argc, argv);
  } catch (const std::exception& e) {
    std::cerr << "mapalign-load: internal error: " << e.what() << "\n";
    return 1;
  }
}
