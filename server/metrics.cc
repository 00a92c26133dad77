#include "server/metrics.h"

#include <prometheus/exposer.h>

#include <algorithm>
#include <exception>
#include <utility>

#include "absl/strings/str_cat.h"
#include "core/util/version.h"

namespace mapalign::server {
namespace {

// RPCs and pipeline stages: 1 ms .. 60 s.
prometheus::Histogram::BucketBoundaries SecondsBuckets() {
  return {0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0};
}

// Streams that last minutes (Localize and WatchOctoMap sessions, large uploads): 0.1 s .. 4 h.
prometheus::Histogram::BucketBoundaries StreamBuckets() {
  return {0.1,   0.5,   1.0,   5.0,    10.0,   30.0,   60.0,
          120.0, 300.0, 600.0, 1800.0, 3600.0, 7200.0, 14400.0};
}

prometheus::Histogram::BucketBoundaries ConfidenceBuckets() {
  return {0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0};
}

// The streaming RPCs whose wall time is not a request's latency.
bool IsLongStream(const std::string& method) {
  return method == "UploadMap" || method == "GetOctoMap" || method == "Localize" ||
         method == "WatchOctoMap";
}

const char* MissReason(CacheMiss why) {
  switch (why) {
    case CacheMiss::kAbsent:
      return "absent";
    case CacheMiss::kUnusable:
      return "unusable";
    case CacheMiss::kStale:
      return "stale";
  }
  return "absent";
}

}  // namespace

// Stays whole: a flat list of one registration per metric family, the catalogue of /metrics.
Metrics::Metrics() : registry_(std::make_shared<prometheus::Registry>()) {
  prometheus::BuildGauge()
      .Name("mapalign_build_info")
      .Help("Always 1; labels: the server's version and git commit")
      .Register(*registry_)
      .Add({{"version", BuildVersion()}, {"commit", BuildCommit()}})
      .Set(1.0);
  requests_ = &prometheus::BuildCounter()
                   .Name("mapalign_requests_total")
                   .Help("Finished RPCs by method and gRPC status code")
                   .Register(*registry_);
  request_seconds_ = &prometheus::BuildHistogram()
                          .Name("mapalign_request_duration_seconds")
                          .Help("Wall time of finished unary RPCs and Align by method and code")
                          .Register(*registry_);
  stream_seconds_ =
      &prometheus::BuildHistogram()
           .Name("mapalign_stream_duration_seconds")
           .Help(
               "Wall time of finished UploadMap, GetOctoMap, Localize and WatchOctoMap streams "
               "by method and code (buckets up to 4 h)")
           .Register(*registry_);
  stage_seconds_ = &prometheus::BuildHistogram()
                        .Name("mapalign_align_duration_seconds")
                        .Help(
                            "Pipeline time of finished alignments per stage (the stages add up "
                            "to the pipeline's total) by method")
                        .Register(*registry_);
  queue_seconds_ = &prometheus::BuildHistogram()
                        .Name("mapalign_queue_wait_seconds")
                        .Help("Time alignments waited in the queue for a worker, by method")
                        .Register(*registry_);
  confidence_ = &prometheus::BuildHistogram()
                     .Name("mapalign_answer_confidence_ratio")
                     .Help(
                         "Confidence (0..1) of the best hypothesis per answer with a hypothesis "
                         "(Align response, Localize update)")
                     .Register(*registry_);
  no_hypothesis_ = &prometheus::BuildCounter()
                        .Name("mapalign_answers_without_hypothesis_total")
                        .Help("Answers (Align responses, Localize updates) with no hypothesis")
                        .Register(*registry_);
  for (const char* method : {"Align", "Localize"}) {
    confidence_->Add({{"method", method}}, ConfidenceBuckets());
    no_hypothesis_->Add({{"method", method}});
  }
  map_points_ = &prometheus::BuildGauge()
                     .Name("mapalign_map_points")
                     .Help("Points of READY maps (kind: input as read, voxel after the filter)")
                     .Register(*registry_);
  map_descriptors_ = &prometheus::BuildGauge()
                          .Name("mapalign_map_descriptors")
                          .Help("Descriptors of READY maps' indexes")
                          .Register(*registry_);
  cache_hits_ = &prometheus::BuildCounter()
                     .Name("mapalign_index_cache_hits_total")
                     .Help("Map indexes read from the cache dir")
                     .Register(*registry_)
                     .Add({});
  cache_misses_ = &prometheus::BuildCounter()
                       .Name("mapalign_index_cache_misses_total")
                       .Help(
                           "Map indexes built although a cache dir is set, by reason (absent, "
                           "unusable, stale)")
                       .Register(*registry_);
  for (CacheMiss why : {CacheMiss::kAbsent, CacheMiss::kUnusable, CacheMiss::kStale}) {
    cache_misses_->Add({{"reason", MissReason(why)}});
  }
  in_flight_ = &prometheus::BuildGauge()
                    .Name("mapalign_in_flight_requests")
                    .Help("RPCs started and not finished")
                    .Register(*registry_)
                    .Add({});
  sessions_ = &prometheus::BuildGauge()
                   .Name("mapalign_localize_sessions_in_flight")
                   .Help("Localize sessions accepted and not finished")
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

int Metrics::port() const {
  if (exposer_ == nullptr) return 0;
  const std::vector<int> ports = exposer_->GetListeningPorts();
  return ports.empty() ? 0 : ports.front();
}

void Metrics::RequestDone(const std::string& method, absl::StatusCode code, double seconds) {
  const std::string code_name = absl::StatusCodeToString(code);
  requests_->Add({{"method", method}, {"code", code_name}}).Increment();
  if (IsLongStream(method)) {
    stream_seconds_->Add({{"method", method}, {"code", code_name}}, StreamBuckets())
        .Observe(seconds);
  } else {
    request_seconds_->Add({{"method", method}, {"code", code_name}}, SecondsBuckets())
        .Observe(seconds);
  }
}

void Metrics::AlignStages(const std::string& method, const StageTimings& t) {
  const double counted =
      t.preprocessing + t.keypoints + t.descriptors + t.matching + t.estimation + t.refinement;
  const std::pair<const char*, double> stages[] = {
      {"preprocessing", t.preprocessing},
      {"keypoints", t.keypoints},
      {"descriptors", t.descriptors},
      {"matching", t.matching},
      {"estimation", t.estimation},
      {"refinement", t.refinement},
      {"other", std::max(0.0, t.total - counted)}};  // set-up and bookkeeping between stages
  for (const auto& [name, ms] : stages) {
    stage_seconds_->Add({{"method", method}, {"stage", name}}, SecondsBuckets())
        .Observe(ms / 1000.0);
  }
}

void Metrics::QueueWait(const std::string& method, double ms) {
  queue_seconds_->Add({{"method", method}}, SecondsBuckets()).Observe(ms / 1000.0);
}

void Metrics::Answer(const std::string& method, std::optional<double> best_confidence) {
  if (best_confidence) {
    confidence_->Add({{"method", method}}, ConfidenceBuckets()).Observe(*best_confidence);
  } else {
    no_hypothesis_->Add({{"method", method}}).Increment();
  }
}

void Metrics::InFlight(int delta) { in_flight_->Increment(delta); }

void Metrics::LocalizeSessions(int delta) { sessions_->Increment(delta); }

void Metrics::SetQueueDepth(double depth) { queue_depth_->Set(depth); }

void Metrics::SetMapSize(const std::string& map_id, double input_points, double voxel_points,
                         double descriptors) {
  map_points_->Add({{"map_id", map_id}, {"kind", "input"}}).Set(input_points);
  map_points_->Add({{"map_id", map_id}, {"kind", "voxel"}}).Set(voxel_points);
  map_descriptors_->Add({{"map_id", map_id}}).Set(descriptors);
}

void Metrics::CacheHit() { cache_hits_->Increment(); }

void Metrics::CacheMissed(CacheMiss why) {
  cache_misses_->Add({{"reason", MissReason(why)}}).Increment();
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
