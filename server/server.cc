#include "server/server.h"

#include <grpcpp/ext/proto_server_reflection_plugin.h>
#include <grpcpp/grpcpp.h>
#include <grpcpp/health_check_service_interface.h>
#include <signal.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <condition_variable>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <thread>

#include "absl/strings/str_cat.h"
#include "core/pipeline/presets.h"
#include "core/util/file.h"
#include "net/tls.h"
#include "proto/errors.h"
#include "server/alignment_service.h"
#include "server/fusion_service.h"
#include "server/map_service.h"

namespace mapalign::server {
namespace {

absl::Status WritePortFile(const std::string& path, int port) {
  return WriteFileAtomically(path, absl::StrCat(port, "\n"));
}

// The preset overrides the flags give (voxel size, descriptor radius, threads).
PresetOverrides PresetOverridesFrom(const ServerOptions& options) {
  PresetOverrides ov;
  ov.voxel_size = options.voxel_size;
  ov.descriptor_radius = options.descriptor_radius;
  ov.threads = options.threads;
  return ov;
}

// Checks every start-up map's id and that its file exists.
absl::Status CheckStartupMapFlags(const ServerOptions& options) {
  for (const MapSpec& m : options.maps) {
    if (absl::Status s = MapStore::ValidateId(m.id); !s.ok()) return s;
    std::error_code ec;
    if (!std::filesystem::is_regular_file(m.path, ec)) {
      return absl::NotFoundError(absl::StrCat("--map ", m.id, ": file not found: ", m.path));
    }
  }
  return absl::OkStatus();
}

// The listener's credentials and the bearer tokens (null: none) the flags ask for.
struct Security {
  std::shared_ptr<grpc::ServerCredentials> credentials;
  std::unique_ptr<TokenTable> tokens;
};

// Loads the TLS files (plaintext without them) and the token file.
absl::StatusOr<Security> LoadSecurity(const ServerOptions& options) {
  Security sec;
  sec.credentials = grpc::InsecureServerCredentials();
  if (!options.tls_cert.empty() || !options.tls_key.empty() || !options.tls_client_ca.empty()) {
    auto c = tls::MakeServerCredentials(
        tls::TlsFiles{options.tls_cert, options.tls_key, options.tls_client_ca});
    if (!c.ok()) return c.status();
    sec.credentials = *c;
  }
  if (!options.tokens_file.empty()) {
    auto t = TokenTable::Load(options.tokens_file);
    if (!t.ok()) return t.status();
    sec.tokens = std::make_unique<TokenTable>(std::move(*t));
  }
  return sec;
}

// Warns about plaintext gRPC and about running without tokens.
void WarnIfInsecure(const ServerOptions& options, bool has_tokens) {
  if (options.tls_cert.empty()) {
    spdlog::warn(
        "INSECURE: plaintext gRPC (no --tls-cert): traffic{} can be read and altered on the "
        "network",
        has_tokens ? " and bearer tokens" : "");
  }
  if (!has_tokens) {
    spdlog::warn(
        "INSECURE: no --tokens: every caller may do everything, including LoadMap and "
        "UploadMap");
  }
}

// The map store's options from the flags, the preset and its overrides.
MapStoreOptions MapStoreOptionsFrom(const ServerOptions& options, const AlignParams& align,
                                    const PresetOverrides& ov, const ServerHooks& hooks) {
  MapStoreOptions store;
  store.cache_dir = options.cache_dir;
  store.align = align;
  if (options.voxel_size == 0.0) store.voxel_from_map = ov;
  store.load.las_units = options.units;
  store.max_file_bytes = options.max_map_file_bytes;
  store.max_points = options.max_map_points;
  store.max_abs_coordinate = options.max_abs_coordinate;
  store.before_build = hooks.before_build;
  store.fusion.map.resolution = options.fusion_resolution;
  store.fusion.snapshot_interval_s = options.fusion_snapshot_interval_s;
  return store;
}

// Warns when connections that reach their maximum age may cut calls still allowed to run.
void WarnIfGraceShort(const ServerOptions& options) {
  if (options.max_connection_age_s > 0 &&
      options.max_connection_age_grace_s < std::max(options.max_session_s, options.max_stream_s)) {
    spdlog::warn(
        "--max-connection-age-grace-s {:.0f} is shorter than the longest call allowed ({:.0f} s): "
        "Localize sessions and uploads still open {:.0f} s after their connection's age ({:.0f} "
        "s) end with UNAVAILABLE",
        options.max_connection_age_grace_s, std::max(options.max_session_s, options.max_stream_s),
        options.max_connection_age_grace_s, options.max_connection_age_s);
  }
}

// Removes the partial files of a server killed while it wrote a cache entry or a snapshot
// (before this one writes any). They would never be read, only fill the disk.
void RemoveStaleCacheTemporaries(const std::string& cache_dir) {
  if (cache_dir.empty()) return;
  absl::StatusOr<int> removed = RemoveStaleTemporaries(cache_dir);
  if (!removed.ok()) {
    spdlog::warn("cache: {}", removed.status().ToString());
  } else if (*removed > 0) {
    spdlog::info("cache: removed {} partial file(s) left by a server that was killed while writing",
                 *removed);
  }
}

}  // namespace

absl::StatusOr<std::unique_ptr<Server>> Server::Start(const ServerOptions& options,
                                                      ServerHooks hooks) {
  const PresetOverrides ov = PresetOverridesFrom(options);
  auto align = MakePreset(options.preset, ov);
  if (!align.ok()) return align.status();
  if (absl::Status st = CheckStartupMapFlags(options); !st.ok()) return st;
  absl::StatusOr<Security> security = LoadSecurity(options);
  if (!security.ok()) return security.status();
  WarnIfInsecure(options, security->tokens != nullptr);

  // From here on an error return destroys `s`, whose destructor shuts down what was started.
  std::unique_ptr<Server> s(new Server());
  if (absl::Status st = s->InitCore(options, std::move(security->tokens)); !st.ok()) return st;
  RemoveStaleCacheTemporaries(options.cache_dir);
  MapStoreOptions store = MapStoreOptionsFrom(options, *align, ov, hooks);
  s->InitServices(std::move(store), std::move(hooks));
  if (absl::Status st = s->Listen(security->credentials); !st.ok()) return st;
  if (absl::Status st = s->ListenHealth(); !st.ok()) return st;
  if (absl::Status st = s->LoadStartupMaps(); !st.ok()) return st;
  s->LogStarted(align->preset);
  return s;
}

absl::Status Server::InitCore(const ServerOptions& options, std::unique_ptr<TokenTable> tokens) {
  options_ = options;
  tokens_ = std::move(tokens);
  auth_ = std::make_unique<Authenticator>(tokens_.get());
  watchdog_ = std::make_unique<StreamWatchdog>();
  const auto busy_delay = BusyRetryDelay(options);
  stream_slots_ = std::make_unique<Slots>(options.max_streams, "Align/UploadMap streams",
                                          wire::reason::kStreamsFull, busy_delay);
  upload_slots_ = std::make_unique<Slots>(options.max_uploads, "UploadMap streams",
                                          wire::reason::kUploadsFull, busy_delay);
  session_slots_ = std::make_unique<Slots>(options.max_sessions, "Localize sessions",
                                           wire::reason::kSessionsFull, busy_delay);
  metrics_ = std::make_unique<Metrics>();
  if (!options.metrics.empty()) {
    if (absl::Status st = metrics_->Expose(options.metrics); !st.ok()) return st;
    spdlog::info("metrics on port {} (address {}, path /metrics)", metrics_->port(),
                 options.metrics);
  }
  return absl::OkStatus();
}

void Server::InitServices(MapStoreOptions store, ServerHooks hooks) {
  maps_ = std::make_unique<MapStore>(std::move(store), metrics_.get());
  pool_ = std::make_unique<WorkerPool>(options_.workers, options_.max_queue);
  context_ = std::make_unique<ServiceContext>();
  context_->options = &options_;
  context_->maps = maps_.get();
  context_->pool = pool_.get();
  context_->metrics = metrics_.get();
  context_->hooks = std::move(hooks);
  context_->auth = auth_.get();
  context_->watchdog = watchdog_.get();
  context_->streams = stream_slots_.get();
  context_->uploads = upload_slots_.get();
  context_->sessions = session_slots_.get();
  map_service_ = std::make_unique<MapServiceImpl>(context_.get());
  alignment_service_ = std::make_unique<AlignmentServiceImpl>(context_.get());
  fusion_service_ = std::make_unique<FusionServiceImpl>(context_.get());
}

absl::Status Server::Listen(const std::shared_ptr<grpc::ServerCredentials>& credentials) {
  grpc::EnableDefaultHealthCheckService(true);
  grpc::reflection::InitProtoReflectionServerBuilderPlugin();
  grpc::ServerBuilder builder;
  builder.AddListeningPort(options_.listen, credentials, &port_);
  builder.SetMaxReceiveMessageSize(options_.max_message_bytes);
  for (const auto& [name, value] : ServerChannelArgs(options_)) {
    builder.AddChannelArgument(name, value);
  }
  WarnIfGraceShort(options_);
  builder.RegisterService(map_service_.get());
  builder.RegisterService(alignment_service_.get());
  builder.RegisterService(fusion_service_.get());
  grpc_ = builder.BuildAndStart();
  if (grpc_ == nullptr || port_ == 0) {
    return absl::UnavailableError(absl::StrCat("cannot listen on ", options_.listen));
  }
  return absl::OkStatus();
}

absl::Status Server::ListenHealth() {
  if (options_.health_listen.empty()) return absl::OkStatus();
  // Only grpc.health.v1 (the default service every server gets), plaintext: for probes that
  // cannot speak TLS (Kubernetes' native gRPC probes). Its status follows the main server's.
  grpc::ServerBuilder health;
  health.AddListeningPort(options_.health_listen, grpc::InsecureServerCredentials(), &health_port_);
  for (const auto& [name, value] : ServerChannelArgs(options_)) {
    health.AddChannelArgument(name, value);
  }
  health_grpc_ = health.BuildAndStart();
  if (health_grpc_ == nullptr || health_port_ == 0) {
    return absl::UnavailableError(
        absl::StrCat("cannot listen on ", options_.health_listen, " (--health-listen)"));
  }
  spdlog::info("health-only listener on port {} (address {})", health_port_,
               options_.health_listen);
  return absl::OkStatus();
}

absl::Status Server::LoadStartupMaps() {
  for (const MapSpec& m : options_.maps) startup_maps_.push_back(m.id);
  UpdateHealth();
  maps_->SetListener([this] { UpdateHealth(); });
  for (const MapSpec& m : options_.maps) {
    if (absl::Status st = maps_->LoadFile(m.id, m.path); !st.ok()) return st;
  }
  UpdateHealth();
  return absl::OkStatus();
}

void Server::LogStarted(const std::string& preset) const {
  spdlog::info("listening on port {} (address {}), {} workers, queue {}, preset {}, cache {}",
               port_, options_.listen, options_.workers, options_.max_queue, preset,
               options_.cache_dir.empty() ? "off" : options_.cache_dir);
  spdlog::info("security: tls={} mtls={} tokens={}", options_.tls_cert.empty() ? "off" : "on",
               options_.tls_client_ca.empty() ? "off" : "on",
               tokens_ ? std::to_string(tokens_->size()) : std::string("off"));
}

Server::~Server() {
  Shutdown(std::chrono::milliseconds(static_cast<long long>(options_.shutdown_grace_s * 1000)));
}

bool Server::serving() const { return serving_; }

void Server::SetStartupFailureListener(std::function<void(const absl::Status&)> on_failure) {
  absl::Status failed;
  std::function<void(const absl::Status&)> notify;
  {
    std::lock_guard<std::mutex> lock(startup_mu_);
    on_startup_failure_ = std::move(on_failure);
    failed = startup_failure_;
    notify = on_startup_failure_;
  }
  if (!failed.ok() && notify) notify(failed);
}

void Server::StartupMapFailed(const std::string& id, const std::string& error) {
  std::function<void(const absl::Status&)> notify;
  absl::Status failure;
  {
    std::lock_guard<std::mutex> lock(startup_mu_);
    if (!failed_startup_maps_.insert(id).second) return;  // reported already
    if (options_.keep_serving_on_map_failure) {
      spdlog::error(
          "start-up map '{}' failed to load: {}; serving the other maps "
          "(--keep-serving-on-map-failure)",
          id, error);
      return;
    }
    if (!startup_failure_.ok()) return;
    startup_failure_ = absl::FailedPreconditionError(
        absl::StrCat("start-up map '", id, "' failed to load: ", error,
                     " (--keep-serving-on-map-failure serves the other maps instead)"));
    failure = startup_failure_;
    notify = on_startup_failure_;
  }
  if (notify) notify(failure);
}

void Server::UpdateHealth() {
  // Shutdown takes this lock once before it resets maps_ (read here): no call outlives that.
  std::lock_guard<std::mutex> lock(health_mu_);
  if (shut_down_ || grpc_ == nullptr) return;
  bool all_ready = true;
  for (const std::string& id : startup_maps_) {
    auto m = maps_->Get(id);
    if (m.ok() && m->state == MapState::kFailed) {
      StartupMapFailed(id, m->error);
      // With --keep-serving-on-map-failure a failed start-up map does not hold health down.
      if (options_.keep_serving_on_map_failure) continue;
    }
    if (!m.ok() || m->state != MapState::kReady) all_ready = false;
  }
  if (all_ready != serving_.exchange(all_ready) || !all_ready) {
    grpc_->GetHealthCheckService()->SetServingStatus(all_ready);
    if (health_grpc_ != nullptr) health_grpc_->GetHealthCheckService()->SetServingStatus(all_ready);
    if (all_ready) spdlog::info("health SERVING: all {} start-up maps ready", startup_maps_.size());
  }
}

void Server::Shutdown(std::chrono::milliseconds grace) {
  if (shut_down_.exchange(true)) return;
  // Waits out an UpdateHealth in progress on the map loader (later ones see shut_down_): it reads
  // maps_, reset below, and could set SERVING again after the NOT_SERVING here.
  { std::lock_guard<std::mutex> lock(health_mu_); }
  if (health_grpc_ != nullptr) health_grpc_->GetHealthCheckService()->SetServingStatus(false);
  if (grpc_ != nullptr) {
    grpc_->GetHealthCheckService()->SetServingStatus(false);
    // After the grace period gRPC cancels what is still running; alignments see it at the next
    // stage boundary and finish, so Shutdown returns.
    grpc_->Shutdown(std::chrono::system_clock::now() + grace);
    grpc_->Wait();
  }
  if (health_grpc_ != nullptr) {
    health_grpc_->Shutdown(std::chrono::system_clock::now());
    health_grpc_->Wait();
  }
  pool_.reset();  // runs what was accepted (cancelled by now), joins
  maps_.reset();  // cancels a build in progress
  spdlog::info("server stopped");
}

absl::Status RunServer(const ServerOptions& options) {
  // Block the signals in every thread (threads inherit the mask) and take them synchronously here:
  // no async-signal-safety concerns.
  sigset_t set;
  sigemptyset(&set);
  sigaddset(&set, SIGINT);
  sigaddset(&set, SIGTERM);
  pthread_sigmask(SIG_BLOCK, &set, nullptr);
  // Ends the wait below: a signal (from the thread in sigwait) or a failed start-up map (from the
  // map loader). Shared: the loader may still call while the server shuts down.
  struct Stop {
    std::mutex mu;
    std::condition_variable cv;
    bool done = false;
    int signal = 0;
    absl::Status failure;
  };
  auto stop = std::make_shared<Stop>();
  auto server = Server::Start(options);
  if (!server.ok()) return server.status();
  if (!options.port_file.empty()) {
    if (absl::Status s = WritePortFile(options.port_file, (*server)->port()); !s.ok()) return s;
  }
  std::thread signals([stop, set] {
    int sig = 0;
    sigwait(&set, &sig);
    std::lock_guard<std::mutex> lock(stop->mu);
    stop->signal = sig;
    stop->done = true;
    stop->cv.notify_all();
  });
  (*server)->SetStartupFailureListener([stop](const absl::Status& failure) {
    std::lock_guard<std::mutex> lock(stop->mu);
    if (stop->done) return;
    stop->failure = failure;
    stop->done = true;
    stop->cv.notify_all();
  });
  absl::Status failure;
  {
    std::unique_lock<std::mutex> lock(stop->mu);
    stop->cv.wait(lock, [&] { return stop->done; });
    failure = stop->failure;
  }
  if (!failure.ok()) {
    // SIGTERM blocked, directed at the thread in sigwait: it returns from the wait.
    pthread_kill(signals.native_handle(), SIGTERM);
    spdlog::error("{}: shutting down", std::string(failure.message()));
  } else {
    spdlog::info("signal {} received: shutting down (grace {:.1f} s)", stop->signal,
                 options.shutdown_grace_s);
  }
  signals.join();
  (*server)->Shutdown(
      std::chrono::milliseconds(static_cast<long long>(options.shutdown_grace_s * 1000)));
  return failure;
}

}  // namespace mapalign::server
