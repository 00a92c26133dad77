#include "core/estimation/estimator.h"

#include <string>
#include <utility>

#include "absl/strings/str_cat.h"

namespace mapalign {
namespace {

// The variant's alternatives, visited in one place (std::visit with overloads).
template <class... Fs>
struct Overloaded : Fs... {
  using Fs::operator()...;
};
template <class... Fs>
Overloaded(Fs...) -> Overloaded<Fs...>;

}  // namespace

const char* EstimatorKindName(EstimatorKind kind) {
  switch (kind) {
    case EstimatorKind::kRansac:
      return "ransac";
    case EstimatorKind::kFgr:
      return "fgr";
    case EstimatorKind::kClique:
      return "clique";
  }
  return "unknown";
}

absl::StatusOr<EstimatorKind> ParseEstimatorKind(std::string_view name) {
  for (const EstimatorKind k :
       {EstimatorKind::kRansac, EstimatorKind::kFgr, EstimatorKind::kClique}) {
    if (name == EstimatorKindName(k)) return k;
  }
  return absl::InvalidArgumentError(
      absl::StrCat("unknown estimator '", std::string(name), "' (ransac, fgr, clique)"));
}

EstimatorKind KindOf(const EstimatorParams& params) {
  return std::visit(Overloaded{[](const RansacParams&) { return EstimatorKind::kRansac; },
                               [](const FgrParams&) { return EstimatorKind::kFgr; },
                               [](const CliqueParams&) { return EstimatorKind::kClique; }},
                    params);
}

double InlierThreshold(const EstimatorParams& params) {
  return std::visit(Overloaded{[](const RansacParams& p) { return p.inlier_threshold; },
                               [](const FgrParams& p) { return p.inlier_threshold; },
                               [](const CliqueParams& p) {
                                 return p.inlier_threshold > 0 ? p.inlier_threshold : p.noise_bound;
                               }},
                    params);
}

absl::StatusOr<EstimateResult> Estimate(const PointPairs& pairs, const EstimatorParams& params) {
  EstimateResult out;
  out.inlier_threshold = InlierThreshold(params);
  if (pairs.size() < 3) return out;
  absl::Status status = std::visit(Overloaded{[&](const RansacParams& p) -> absl::Status {
                                                auto c = EstimateRansac(pairs, p);
                                                if (!c.ok()) return c.status();
                                                out.candidates = std::move(*c);
                                                return absl::OkStatus();
                                              },
                                              [&](const FgrParams& p) -> absl::Status {
                                                auto c = EstimateFgr(pairs, p);
                                                if (!c.ok()) return c.status();
                                                if (c->inliers > 0)
                                                  out.candidates.push_back(std::move(*c));
                                                return absl::OkStatus();
                                              },
                                              [&](const CliqueParams& p) -> absl::Status {
                                                auto c = EstimateClique(pairs, p);
                                                if (!c.ok()) return c.status();
                                                out.candidates = std::move(c->candidates);
                                                out.stats.clique = c->stats;
                                                return absl::OkStatus();
                                              }},
                                   params);
  if (!status.ok()) return status;
  return out;
}

}  // namespace mapalign
