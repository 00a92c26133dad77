#include "server/metrics.h"

#include <prometheus/exposer.h>

#include <exception>

#include "absl/strings/str_cat.h"

namespace mapalign::server {
namespace {

prometheus::Histogram::BucketBoundaries SecondsBuckets() {
  return {0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0};
}

}  // namespace

Metrics::Metrics() : registry_(std::make_shared<prometheus::Registry>()) {
  requests_ = &prometheus::BuildCounter()
                   .Name("mapalign_requests_total")
                   .Help("Finished RPCs by method and gRPC status code")
                   .Register(*registry_);
  request_seconds_ = &prometheus::BuildHistogram()
                          .Name("mapalign_request_duration_seconds")
                          .Help("Wall time of finished RPCs by method")
                          .Register(*registry_);
  stage_seconds_ = &prometheus::BuildHistogram()
                        .Name("mapalign_align_stage_duration_seconds")
                        .Help("Time per alignment stage (queue = waiting for a worker)")
                        .Register(*registry_);
  map_points_ = &prometheus::BuildGauge()
                     .Name("mapalign_map_points")
                     .Help("Sizes of READY maps (kind: input, voxel, descriptors)")
                     .Register(*registry_);
  in_flight_ = &prometheus::BuildGauge()
                    .Name("mapalign_in_flight_requests")
                    .Help("RPCs started and not finished")
                    .Register(*registry_)
                    .Add({});
  queue_depth_ = &prometheus::BuildGauge()
                      .Name("mapalign_align_queue_depth")
                      .Help("Alignments waiting for a worker")
                      .Register(*registry_)
                      .Add({});
}

Metrics::~Metrics() = default;

absl::Status Metrics::Expose(const std::string& bind) {
  try {
    exposer_ = std::make_unique<prometheus::Exposer>(bind);
  } catch (const std::exception& e) {
    return absl::UnavailableError(absl::StrCat("cannot serve metrics on ", bind, ": ", e.what()));
  }
  exposer_->RegisterCollectable(registry_);
  return absl::OkStatus();
}

void Metrics::RequestDone(const std::string& method, absl::StatusCode code, double seconds) {
  requests_->Add({{"method", method}, {"code", absl::StatusCodeToString(code)}}).Increment();
  request_seconds_->Add({{"method", method}}, SecondsBuckets()).Observe(seconds);
}

void Metrics::AlignStages(const StageTimings& t, double queue_ms) {
  const std::pair<const char*, double> stages[] = {
      {"queue", queue_ms},          {"preprocessing", t.preprocessing},
      {"keypoints", t.keypoints},   {"descriptors", t.descriptors},
      {"matching", t.matching},     {"estimation", t.estimation},
      {"refinement", t.refinement}, {"total", t.total}};
  for (const auto& [name, ms] : stages) {
    stage_seconds_->Add({{"stage", name}}, SecondsBuckets()).Observe(ms / 1000.0);
  }
}

void Metrics::InFlight(int delta) { in_flight_->Increment(delta); }

void Metrics::SetQueueDepth(double depth) { queue_depth_->Set(depth); }

void Metrics::SetMapSize(const std::string& map_id, double input_points, double voxel_points,
                         double descriptors) {
  map_points_->Add({{"map_id", map_id}, {"kind", "input"}}).Set(input_points);
  map_points_->Add({{"map_id", map_id}, {"kind", "voxel"}}).Set(voxel_points);
  map_points_->Add({{"map_id", map_id}, {"kind", "descriptors"}}).Set(descriptors);
}

double Metrics::RequestCount(const std::string& method, absl::StatusCode code) const {
  const std::string code_name = absl::StatusCodeToString(code);
  for (const auto& family : registry_->Collect()) {
    if (family.name != "mapalign_requests_total") continue;
    for (const auto& m : family.metric) {
      bool method_ok = false, code_ok = false;
      for (const auto& l : m.label) {
        if (l.name == "method" && l.value == method) method_ok = true;
        if (l.name == "code" && l.value == code_name) code_ok = true;
      }
      if (method_ok && code_ok) return m.counter.value;
    }
  }
  return 0.0;
}

}  // namespace mapalign::server
