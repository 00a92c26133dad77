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

}  // namespace

absl::StatusOr<std::unique_ptr<Server>> Server::Start(const ServerOptions& options,
                                                      ServerHooks hooks) {
  PresetOverrides ov;
  ov.voxel_size = options.voxel_size;
  ov.descriptor_radius = options.descriptor_radius;
  ov.threads = options.threads;
  auto align = MakePreset(options.preset, ov);
  if (!align.ok()) return align.status();
  for (const MapSpec& m : options.maps) {
    if (absl::Status s = MapStore::ValidateId(m.id); !s.ok()) return s;
    std::error_code ec;
    if (!std::filesystem::is_regular_file(m.path, ec)) {
      return absl::NotFoundError(absl::StrCat("--map ", m.id, ": file not found: ", m.path));
    }
  }

  std::shared_ptr<grpc::ServerCredentials> credentials = grpc::InsecureServerCredentials();
  if (!options.tls_cert.empty() || !options.tls_key.empty() || !options.tls_client_ca.empty()) {
    auto c = tls::MakeServerCredentials(
        tls::TlsFiles{options.tls_cert, options.tls_key, options.tls_client_ca});
    if (!c.ok()) return c.status();
    credentials = *c;
  }
  std::unique_ptr<TokenTable> tokens;
  if (!options.tokens_file.empty()) {
    auto t = TokenTable::Load(options.tokens_file);
    if (!t.ok()) return t.status();
    tokens = std::make_unique<TokenTable>(std::move(*t));
  }
  if (options.tls_cert.empty()) {
    spdlog::warn(
        "INSECURE: plaintext gRPC (no --tls-cert): traffic{} can be read and altered on the "
        "network",
        tokens ? " and bearer tokens" : "");
  }
  if (!tokens) {
    spdlog::warn(
        "INSECURE: no --tokens: every caller may do everything, including LoadMap and "
        "UploadMap");
  }

  std::unique_ptr<Server> s(new Server());
  s->options_ = options;
  s->tokens_ = std::move(tokens);
  s->auth_ = std::make_unique<Authenticator>(s->tokens_.get());
  s->watchdog_ = std::make_unique<StreamWatchdog>();
  const auto busy_delay = BusyRetryDelay(options);
  s->stream_slots_ = std::make_unique<Slots>(options.max_streams, "Align/UploadMap streams",
                                             wire::reason::kStreamsFull, busy_delay);
  s->upload_slots_ = std::make_unique<Slots>(options.max_uploads, "UploadMap streams",
                                             wire::reason::kUploadsFull, busy_delay);
  s->session_slots_ = std::make_unique<Slots>(options.max_sessions, "Localize sessions",
                                              wire::reason::kSessionsFull, busy_delay);
  s->metrics_ = std::make_unique<Metrics>();
  if (!options.metrics.empty()) {
    if (absl::Status st = s->metrics_->Expose(options.metrics); !st.ok()) return st;
    spdlog::info("metrics on port {} (address {}, path /metrics)", s->metrics_->port(),
                 options.metrics);
  }
  MapStoreOptions store;
  store.cache_dir = options.cache_dir;
  store.align = *align;
  if (options.voxel_size == 0.0) store.voxel_from_map = ov;
  store.load.las_units = options.units;
  store.max_file_bytes = options.max_map_file_bytes;
  store.max_points = options.max_map_points;
  store.max_abs_coordinate = options.max_abs_coordinate;
  store.before_build = hooks.before_build;
  store.fusion.map.resolution = options.fusion_resolution;
  store.fusion.snapshot_interval_s = options.fusion_snapshot_interval_s;
  s->maps_ = std::make_unique<MapStore>(std::move(store), s->metrics_.get());
  s->pool_ = std::make_unique<WorkerPool>(options.workers, options.max_queue);
  s->context_ = std::make_unique<ServiceContext>();
  s->context_->options = &s->options_;
  s->context_->maps = s->maps_.get();
  s->context_->pool = s->pool_.get();
  s->context_->metrics = s->metrics_.get();
  s->context_->hooks = std::move(hooks);
  s->context_->auth = s->auth_.get();
  s->context_->watchdog = s->watchdog_.get();
  s->context_->streams = s->stream_slots_.get();
  s->context_->uploads = s->upload_slots_.get();
  s->context_->sessions = s->session_slots_.get();
  s->map_service_ = std::make_unique<MapServiceImpl>(s->context_.get());
  s->alignment_service_ = std::make_unique<AlignmentServiceImpl>(s->context_.get());
  s->fusion_service_ = std::make_unique<FusionServiceImpl>(s->context_.get());

  grpc::EnableDefaultHealthCheckService(true);
  grpc::reflection::InitProtoReflectionServerBuilderPlugin();
  grpc::ServerBuilder builder;
  builder.AddListeningPort(options.listen, credentials, &s->port_);
  builder.SetMaxReceiveMessageSize(options.max_message_bytes);
  for (const auto& [name, value] : ServerChannelArgs(options)) {
    builder.AddChannelArgument(name, value);
  }
  if (options.max_connection_age_s > 0 &&
      options.max_connection_age_grace_s < std::max(options.max_session_s, options.max_stream_s)) {
    spdlog::warn(
        "--max-connection-age-grace-s {:.0f} is shorter than the longest call allowed ({:.0f} s): "
        "Localize sessions and uploads still open {:.0f} s after their connection's age ({:.0f} "
        "s) end with UNAVAILABLE",
        options.max_connection_age_grace_s, std::max(options.max_session_s, options.max_stream_s),
        options.max_connection_age_grace_s, options.max_connection_age_s);
  }
  builder.RegisterService(s->map_service_.get());
  builder.RegisterService(s->alignment_service_.get());
  builder.RegisterService(s->fusion_service_.get());
  s->grpc_ = builder.BuildAndStart();
  if (s->grpc_ == nullptr || s->port_ == 0) {
    return absl::UnavailableError(absl::StrCat("cannot listen on ", options.listen));
  }
  if (!options.health_listen.empty()) {
    // Only grpc.health.v1 (the default service every server gets), plaintext: for probes that
    // cannot speak TLS (Kubernetes' native gRPC probes). Its status follows the main server's.
    grpc::ServerBuilder health;
    health.AddListeningPort(options.health_listen, grpc::InsecureServerCredentials(),
                            &s->health_port_);
    for (const auto& [name, value] : ServerChannelArgs(options)) {
      health.AddChannelArgument(name, value);
    }
    s->health_grpc_ = health.BuildAndStart();
    if (s->health_grpc_ == nullptr || s->health_port_ == 0) {
      return absl::UnavailableError(
          absl::StrCat("cannot listen on ", options.health_listen, " (--health-listen)"));
    }
    spdlog::info("health-only listener on port {} (address {})", s->health_port_,
                 options.health_listen);
  }
  for (const MapSpec& m : options.maps) s->startup_maps_.push_back(m.id);
  s->UpdateHealth();
  Server* raw = s.get();
  s->maps_->SetListener([raw] { raw->UpdateHealth(); });
  for (const MapSpec& m : options.maps) {
    if (absl::Status st = s->maps_->LoadFile(m.id, m.path); !st.ok()) return st;
  }
  s->UpdateHealth();
  spdlog::info("listening on port {} (address {}), {} workers, queue {}, preset {}, cache {}",
               s->port_, options.listen, options.workers, options.max_queue, align->preset,
               options.cache_dir.empty() ? "off" : options.cache_dir);
  spdlog::info("security: tls={} mtls={} tokens={}", options.tls_cert.empty() ? "off" : "on",
               options.tls_client_ca.empty() ? "off" : "on",
               s->tokens_ ? std::to_string(s->tokens_->size()) : std::string("off"));
  return s;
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
