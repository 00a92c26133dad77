// The ground-station server: MapService, AlignmentService, grpc.health.v1 and reflection on one
// port, a bounded worker pool for alignments, a map store with a disk cache, Prometheus metrics.
#pragma once

#include <chrono>
#include <functional>
#include <memory>
#include <mutex>
#include <set>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "server/auth.h"
#include "server/options.h"
#include "server/service_context.h"
#include "server/stream_guard.h"

namespace grpc {
class Server;
class ServerCredentials;
}  // namespace grpc

namespace mapalign::server {

class MapServiceImpl;
class AlignmentServiceImpl;
class FusionServiceImpl;

class Server {
 public:
  /// Builds and starts the server and queues options.maps for loading. Health is NOT_SERVING
  /// until every one of them is READY (with options.keep_serving_on_map_failure: or FAILED).
  /// Errors: INVALID_ARGUMENT for a bad preset or map flag, a malformed token file or TLS file;
  /// NOT_FOUND for a missing map, token or TLS file; UNAVAILABLE when an address cannot be bound.
  /// Without TLS or tokens it logs a warning (the flag parser demands --insecure for that;
  /// in-process callers set options.insecure).
  static absl::StatusOr<std::unique_ptr<Server>> Start(const ServerOptions& options,
                                                       ServerHooks hooks = {});
  /// Shutdown(grace from the options), then releases everything.
  ~Server();

  /// The bound gRPC port.
  int port() const { return port_; }
  /// The bound port of the Prometheus exposer (--metrics); 0 when there is none.
  int metrics_port() const { return metrics_->port(); }
  /// The bound port of the health-only listener (--health-listen); 0 when there is none.
  int health_port() const { return health_port_; }
  MapStore& maps() { return *maps_; }
  Metrics& metrics() { return *metrics_; }
  /// True once every start-up map is READY (what health reports).
  bool serving() const;
  /// Align and UploadMap streams holding a slot now (--max-streams).
  int streams_in_use() const { return stream_slots_->in_use(); }
  /// Localize sessions holding a slot now (--max-sessions).
  int sessions_in_use() const { return session_slots_->in_use(); }

  /// Stops accepting RPCs, gives in-flight ones `grace`, then cancels them (they stop at the next
  /// stage boundary). Idempotent.
  void Shutdown(std::chrono::milliseconds grace);

  /// `on_failure` is called once (from the map loader, or at once when it happened already) with
  /// FAILED_PRECONDITION when a start-up map (options.maps) fails to load, unless
  /// options.keep_serving_on_map_failure.
  void SetStartupFailureListener(std::function<void(const absl::Status&)> on_failure);

 private:
  Server() = default;
  // The steps of Start, in the order it runs them.
  // Keeps the options and tokens; makes the auth, watchdog, slots and metrics (exposed if asked).
  absl::Status InitCore(const ServerOptions& options, std::unique_ptr<TokenTable> tokens);
  // Makes the map store, worker pool, service context and the three services.
  void InitServices(MapStoreOptions store, ServerHooks hooks);
  // Builds and starts the main gRPC server (the services, health and reflection) on --listen.
  absl::Status Listen(const std::shared_ptr<grpc::ServerCredentials>& credentials);
  // Starts the health-only listener when --health-listen is set.
  absl::Status ListenHealth();
  // Queues the start-up maps for loading, with health following their states.
  absl::Status LoadStartupMaps();
  // Logs the port, workers, preset, cache and security settings.
  void LogStarted(const std::string& preset) const;
  void UpdateHealth();
  // Logs (once) that start-up map `id` failed and, unless keep_serving_on_map_failure, records
  // the start-up failure and tells the listener.
  void StartupMapFailed(const std::string& id, const std::string& error);

  ServerOptions options_;
  std::vector<std::string> startup_maps_;
  std::unique_ptr<Metrics> metrics_;
  std::unique_ptr<MapStore> maps_;
  std::unique_ptr<WorkerPool> pool_;
  std::unique_ptr<ServiceContext> context_;
  std::unique_ptr<TokenTable> tokens_;
  std::unique_ptr<Authenticator> auth_;
  std::unique_ptr<StreamWatchdog> watchdog_;
  std::unique_ptr<Slots> stream_slots_, upload_slots_, session_slots_;
  std::unique_ptr<MapServiceImpl> map_service_;
  std::unique_ptr<AlignmentServiceImpl> alignment_service_;
  std::unique_ptr<FusionServiceImpl> fusion_service_;
  std::unique_ptr<grpc::Server> grpc_;
  std::unique_ptr<grpc::Server> health_grpc_;  ///< --health-listen: grpc.health.v1 only
  std::atomic<bool> serving_{false};
  std::atomic<bool> shut_down_{false};
  // Held by UpdateHealth (the map loader calls it): Shutdown takes it once before maps_.reset().
  std::mutex health_mu_;
  std::mutex startup_mu_;  ///< guards the three below
  std::set<std::string> failed_startup_maps_;
  absl::Status startup_failure_;
  std::function<void(const absl::Status&)> on_startup_failure_;
  int port_ = 0;
  int health_port_ = 0;
};

/// Runs a server until SIGINT or SIGTERM (then OK), or until a start-up map fails to load (then
/// FAILED_PRECONDITION naming it, unless options.keep_serving_on_map_failure), then shuts down
/// gracefully. Writes the bound port to options.port_file when set.
absl::Status RunServer(const ServerOptions& options);

}  // namespace mapalign::server
