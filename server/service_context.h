// What every RPC handler shares: options, the map store, the worker pool, metrics, and helpers for
// request ids and per-RPC bookkeeping.
#pragma once

#include <grpcpp/server_context.h>

#include <atomic>
#include <chrono>
#include <cstdint>
#include <functional>
#include <string>

#include "absl/status/status.h"
#include "mapalign/v1/mapalign.pb.h"
#include "server/auth.h"
#include "server/map_store.h"
#include "server/metrics.h"
#include "server/options.h"
#include "server/stream_guard.h"
#include "server/worker_pool.h"

namespace mapalign::server {

/// Test hooks (empty in production): called on the worker before a map is aligned against.
struct ServerHooks {
  std::function<void(const std::string& map_id)> before_align;
  std::function<void(const std::string& map_id)> before_build;
};

struct ServiceContext {
  const ServerOptions* options = nullptr;
  MapStore* maps = nullptr;
  WorkerPool* pool = nullptr;
  Metrics* metrics = nullptr;
  ServerHooks hooks;
  std::atomic<std::uint64_t> next_request = 1;
  /// Who may call what (server/auth.h); never null once the server started.
  const Authenticator* auth = nullptr;
  /// Ends idle or overlong client streams; never null once the server started.
  StreamWatchdog* watchdog = nullptr;
  /// Caps on streams in flight (Align + UploadMap), uploads and Localize sessions.
  Slots* streams = nullptr;
  Slots* uploads = nullptr;
  Slots* sessions = nullptr;

  /// The client's x-request-id metadata or `given`, else a new "req-<n>" id.
  std::string RequestId(const grpc::CallbackServerContext* ctx, const std::string& given = "");

  /// OK when the caller of `ctx` may act as `needed`: every handler calls this first and finishes
  /// with the status when it is not OK (UNAUTHENTICATED: missing, malformed or unknown token;
  /// PERMISSION_DENIED: role below `needed`). `caller` (optional) gets who called.
  absl::Status Authorize(const grpc::ServerContextBase* ctx, Role needed,
                         Caller* caller = nullptr) const;
};

/// Counts an RPC in flight from construction to Done(): logs and records its final status once.
class RpcRecord {
 public:
  RpcRecord(ServiceContext* svc, std::string method, std::string request_id);
  /// Records `status` (first call only) and returns it.
  const absl::Status& Done(const absl::Status& status);
  const std::string& request_id() const { return request_id_; }
  /// Replaces the id (a request id given in the stream's header); call before Done.
  void set_request_id(std::string id) { request_id_ = std::move(id); }
  double elapsed_ms() const;

 private:
  ServiceContext* svc_;
  std::string method_;
  std::string request_id_;
  std::chrono::steady_clock::time_point start_;
  std::atomic<bool> done_{false};
  absl::Status status_;
};

/// The wire form of a map's state.
v1::MapInfo MapInfoToProto(const MapSnapshot& m);

/// FAILED_PRECONDITION NOT_FUSION_OWNER: this replica does not write the fused map of `map_id`
/// (--fusion-maps); ErrorInfo metadata "owner" is its owner's address when --fusion-owner names
/// it. `what_to_do` ends the message.
absl::Status NotFusionOwner(const ServerOptions& options, const std::string& map_id,
                            const std::string& what_to_do);

}  // namespace mapalign::server
