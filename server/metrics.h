// Prometheus metrics of the server (prometheus-cpp): requests by method and status, latency per
// stage, in-flight requests, queue depth, map sizes. Optionally served on /metrics by an exposer.
#pragma once

#include <prometheus/counter.h>
#include <prometheus/family.h>
#include <prometheus/gauge.h>
#include <prometheus/histogram.h>
#include <prometheus/registry.h>

#include <memory>
#include <string>

#include "absl/status/status.h"
#include "core/pipeline/extract.h"

namespace prometheus {
class Exposer;
}

namespace mapalign::server {

class Metrics {
 public:
  Metrics();
  ~Metrics();

  /// Serves the registry on http://bind/metrics. Errors: UNAVAILABLE when it cannot bind.
  absl::Status Expose(const std::string& bind);

  /// One finished RPC: its method, final status and wall time [s].
  void RequestDone(const std::string& method, absl::StatusCode code, double seconds);
  /// Per-stage time of one alignment [ms] (exported in seconds).
  void AlignStages(const StageTimings& t_ms, double queue_ms);
  void InFlight(int delta);
  void SetQueueDepth(double depth);
  /// Sizes of a READY map.
  void SetMapSize(const std::string& map_id, double input_points, double voxel_points,
                  double descriptors);

  /// The count of RequestDone(method, code) so far (tests, diagnostics).
  double RequestCount(const std::string& method, absl::StatusCode code) const;
  double in_flight() const { return in_flight_->Value(); }

  const std::shared_ptr<prometheus::Registry>& registry() const { return registry_; }

 private:
  std::shared_ptr<prometheus::Registry> registry_;
  prometheus::Family<prometheus::Counter>* requests_;
  prometheus::Family<prometheus::Histogram>* request_seconds_;
  prometheus::Family<prometheus::Histogram>* stage_seconds_;
  prometheus::Family<prometheus::Gauge>* map_points_;
  prometheus::Gauge* in_flight_;
  prometheus::Gauge* queue_depth_;
  std::unique_ptr<prometheus::Exposer> exposer_;
};

}  // namespace mapalign::server
