// Prometheus metrics of the server (prometheus-cpp), named by Prometheus' conventions (one quantity
// per metric, base units in the name, `_total` on counters): RPCs by method and status, their wall
// time (unary RPCs and Align apart from long streams), time per pipeline stage and waiting for a
// worker, RPCs and Localize sessions in flight, queue depth, map sizes, the index cache, answer
// confidence and the build. Optionally served on /metrics by an exposer. server/README.md lists
// every metric.
#pragma once

#include <prometheus/counter.h>
#include <prometheus/family.h>
#include <prometheus/gauge.h>
#include <prometheus/histogram.h>
#include <prometheus/registry.h>

#include <memory>
#include <optional>
#include <string>

#include "absl/status/status.h"
#include "core/pipeline/extract.h"

namespace prometheus {
class Exposer;
}

namespace mapalign::server {

/// Why a map's index did not come from the cache dir.
enum class CacheMiss {
  kAbsent,    ///< no entry for this content and these parameters
  kUnusable,  ///< an entry that cannot be read (corrupt, truncated, unreadable)
  kStale,     ///< an entry of other content or parameters under this name
};

class Metrics {
 public:
  /// Registers every metric; mapalign_build_info is 1 for this build's version and commit.
  Metrics();
  ~Metrics();

  /// Serves the registry on http://bind/metrics. Errors: UNAVAILABLE when it cannot bind.
  absl::Status Expose(const std::string& bind);
  /// The bound port of the exposer (useful with port 0); 0 when not exposed.
  int port() const;

  /// One finished RPC: its method, final status and wall time [s]. Unary RPCs and Align go to
  /// mapalign_request_duration_seconds, the long streams (UploadMap, GetOctoMap, Localize,
  /// WatchOctoMap) to mapalign_stream_duration_seconds.
  void RequestDone(const std::string& method, absl::StatusCode code, double seconds);
  /// One alignment that ran to its end for `method` (Align, Localize): its stage times [ms] (the
  /// remainder of `t_ms.total` is stage "other", so the stages add up to the total).
  void AlignStages(const std::string& method, const StageTimings& t_ms);
  /// Time [ms] an alignment of `method` waited in the pool's queue for a worker.
  void QueueWait(const std::string& method, double ms);
  /// One answer of `method` (an Align response, a Localize update): the best hypothesis'
  /// confidence, or nullopt when the answer has no hypothesis.
  void Answer(const std::string& method, std::optional<double> best_confidence);
  void InFlight(int delta);
  /// Localize sessions accepted and not finished: +1 at acceptance, -1 at the end.
  void LocalizeSessions(int delta);
  void SetQueueDepth(double depth);
  /// Sizes of a READY map.
  void SetMapSize(const std::string& map_id, double input_points, double voxel_points,
                  double descriptors);
  /// A map index read from the cache dir.
  void CacheHit();
  /// A map index built although a cache dir is set, and why.
  void CacheMissed(CacheMiss why);

  /// The count of RequestDone(method, code) so far (tests, diagnostics).
  double RequestCount(const std::string& method, absl::StatusCode code) const;
  double in_flight() const { return in_flight_->Value(); }
  double localize_sessions() const { return sessions_->Value(); }

  const std::shared_ptr<prometheus::Registry>& registry() const { return registry_; }

 private:
  std::shared_ptr<prometheus::Registry> registry_;
  prometheus::Family<prometheus::Counter>* requests_;
  prometheus::Family<prometheus::Histogram>* request_seconds_;
  prometheus::Family<prometheus::Histogram>* stream_seconds_;
  prometheus::Family<prometheus::Histogram>* stage_seconds_;
  prometheus::Family<prometheus::Histogram>* queue_seconds_;
  prometheus::Family<prometheus::Histogram>* confidence_;
  prometheus::Family<prometheus::Counter>* no_hypothesis_;
  prometheus::Family<prometheus::Gauge>* map_points_;
  prometheus::Family<prometheus::Gauge>* map_descriptors_;
  prometheus::Family<prometheus::Counter>* cache_misses_;
  prometheus::Counter* cache_hits_;
  prometheus::Gauge* in_flight_;
  prometheus::Gauge* sessions_;
  prometheus::Gauge* queue_depth_;
  std::unique_ptr<prometheus::Exposer> exposer_;
};

}  // namespace mapalign::server
