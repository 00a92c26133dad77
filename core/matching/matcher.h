// Nearest neighbours in descriptor space (FLANN), with mutual and ratio filters.
#pragma once

#include <cstdint>
#include <memory>
#include <vector>

#include "absl/status/statusor.h"
#include "core/descriptors/descriptor_set.h"

namespace mapalign {

/// How a DescriptorIndex is organised (FLANN, Muja & Lowe 2014).
struct DescriptorIndexParams {
  enum class Algorithm {
    /// Hierarchical k-means tree with k-means++ seeds drawn from a generator seeded per build
    /// (ScopedSeededRand): the same descriptors give the same index in any process, whatever other
    /// threads do, so registrations are reproducible.
    kKMeansTree,
    /// Randomised kd-forest. FLANN 1.9 shuffles it with std::random_device: not reproducible.
    kKdForest,
    /// One exact kd-tree: reproducible, cheap to build, for small sets (the sub-map side).
    kExact,
  };
  Algorithm algorithm = Algorithm::kKMeansTree;
  int branching = 32;  ///< k-means tree: children per node
  int iterations =
      5;  ///< k-means tree: Lloyd iterations per node (11 costs 1.8x the build, no better matches)
  int trees = 4;  ///< kd-forest: trees
  std::uint32_t seed = 42;
};

/// Matching parameters.
struct MatchParams {
  /// The sub-map's own index (mutual filter): built per request, so cheap to build matters.
  DescriptorIndexParams index{DescriptorIndexParams::Algorithm::kExact};
  int checks = 32;     ///< leaves visited per query (the dense presets use 16: presets.cc)
  int k = 1;           ///< target candidates kept per source descriptor
  bool mutual = true;  ///< keep a pair only if the source is among the target's k nearest sources
  double ratio = 0.0;  ///< Lowe's ratio test d1 < ratio * d2 when in (0, 1); 0 disables it
  int threads = 0;     ///< 0: all cores
};

/// A FLANN index over the rows of a DescriptorSet; immutable and safe to query concurrently.
class DescriptorIndex {
 public:
  /// Builds the index (reproducible for kKMeansTree and a given seed). Errors: INVALID_ARGUMENT for
  /// an empty set or bad params.
  static absl::StatusOr<DescriptorIndex> Build(const DescriptorSet& set,
                                               const DescriptorIndexParams& params = {});
  DescriptorIndex();
  ~DescriptorIndex();
  DescriptorIndex(DescriptorIndex&&) noexcept;
  DescriptorIndex& operator=(DescriptorIndex&&) noexcept;

  /// For each of `n` query rows (dim floats each) finds the k nearest rows: indices and squared
  /// distances, n*k each (-1 where fewer exist). Errors: INVALID_ARGUMENT on a dim mismatch.
  absl::Status Knn(const float* queries, std::size_t n, int dim, int k, int checks, int threads,
                   std::vector<int>* indices, std::vector<float>* sq_distances) const;

  std::size_t size() const;
  int dim() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// A putative correspondence: source row, target row, descriptor distance.
struct DescriptorMatch {
  int source = -1;
  int target = -1;
  float distance = 0.0f;
};

/// The mutual filter: keeps the matches (s, t) whose source s is among target row t's
/// max(1, params.k) nearest source rows, i.e. fewer than that many source rows are strictly closer
/// to t (exact for the default kExact params.index; an approximate index: its k nearest). The
/// kept matches stay in their order. Errors: INVALID_ARGUMENT for kinds that differ or a match
/// that refers to no row.
absl::StatusOr<std::vector<DescriptorMatch>> KeepMutual(const DescriptorSet& source,
                                                        const DescriptorSet& target,
                                                        const std::vector<DescriptorMatch>& matches,
                                                        const MatchParams& params);

/// Matches every source row against `target_index` (built over `target`), then applies the
/// mutual and ratio filters. Errors: INVALID_ARGUMENT for kinds or dims that differ.
absl::StatusOr<std::vector<DescriptorMatch>> MatchDescriptors(const DescriptorSet& source,
                                                              const DescriptorSet& target,
                                                              const DescriptorIndex& target_index,
                                                              const MatchParams& params = {});

/// MatchDescriptors restricted to the target rows flagged in `inside` (one flag per target row):
/// each source row takes its `candidates` nearest target rows (at least params.k) and keeps the
/// nearest params.k of them that are inside, then the mutual check. Querying the full index with a
/// few more neighbours avoids building an index over the region per request; a source row whose
/// candidates all lie outside gets no match. Lowe's ratio test is not applied. Errors:
/// INVALID_ARGUMENT for kinds or dims that differ, an index not over `target`, or `inside` of
/// another size than `target`.
absl::StatusOr<std::vector<DescriptorMatch>> MatchInRegion(
    const DescriptorSet& source, const DescriptorSet& target, const DescriptorIndex& target_index,
    const std::vector<char>& inside, int candidates, const MatchParams& params);

}  // namespace mapalign
