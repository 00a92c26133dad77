// DescriptorIndex: FLANN's index over a descriptor set. In a file of its own so that sanitizer
// builds can leave FLANN's header-only code uninstrumented (core/CMakeLists.txt), as the rest of
// FLANN and PCL is: instrumented, the k-means clustering's distance loops took most of the time
// of each map index build in the sanitizer suite (perf), for checks of third-party code.
#include <omp.h>

#include <algorithm>
#include <flann/flann.hpp>
#include <memory>

#include "absl/strings/str_cat.h"
#include "core/cloud/seeded_rand.h"
#include "core/matching/matcher.h"

namespace mapalign {

struct DescriptorIndex::Impl {
  std::vector<float> data;  // FLANN keeps a pointer to it: it lives as long as the index
  int dim = 0;
  std::size_t rows = 0;
  std::unique_ptr<flann::Index<flann::L2<float>>> index;
};

DescriptorIndex::DescriptorIndex() = default;
DescriptorIndex::~DescriptorIndex() = default;
DescriptorIndex::DescriptorIndex(DescriptorIndex&&) noexcept = default;
DescriptorIndex& DescriptorIndex::operator=(DescriptorIndex&&) noexcept = default;

std::size_t DescriptorIndex::size() const { return impl_ ? impl_->rows : 0; }
int DescriptorIndex::dim() const { return impl_ ? impl_->dim : 0; }

absl::StatusOr<DescriptorIndex> DescriptorIndex::Build(const DescriptorSet& set,
                                                       const DescriptorIndexParams& params) {
  if (set.size() == 0) return absl::InvalidArgumentError("descriptor index: no descriptors");
  if (params.trees < 1 || params.branching < 2 || params.iterations < 1) {
    return absl::InvalidArgumentError(
        "descriptor index: trees >= 1, branching >= 2, iterations >= 1");
  }
  DescriptorIndex out;
  out.impl_ = std::make_unique<Impl>();
  out.impl_->data = set.data;
  out.impl_->dim = set.dim;
  out.impl_->rows = set.size();
  flann::Matrix<float> m(out.impl_->data.data(), out.impl_->rows, set.dim);
  flann::IndexParams index_params;
  if (params.algorithm == DescriptorIndexParams::Algorithm::kKMeansTree) {
    index_params = flann::KMeansIndexParams(params.branching, params.iterations,
                                            flann::FLANN_CENTERS_KMEANSPP);
  } else if (params.algorithm == DescriptorIndexParams::Algorithm::kKdForest) {
    index_params = flann::KDTreeIndexParams(params.trees);
  } else {
    index_params = flann::KDTreeSingleIndexParams();
  }
  // The k-means++ seeds come from rand(): on this thread, from a generator of our own for the
  // build (a global rand() state would be shifted by any other thread calling rand() meanwhile).
  ScopedSeededRand rand_scope(params.seed);
  out.impl_->index = std::make_unique<flann::Index<flann::L2<float>>>(m, index_params);
  out.impl_->index->buildIndex();
  return out;
}

absl::Status DescriptorIndex::Knn(const float* queries, std::size_t n, int dim, int k, int checks,
                                  int threads, std::vector<int>* indices,
                                  std::vector<float>* sq_distances) const {
  if (!impl_) return absl::FailedPreconditionError("descriptor index not built");
  if (dim != impl_->dim) {
    return absl::InvalidArgumentError(
        absl::StrCat("descriptor dim ", dim, " does not match the index (", impl_->dim, ")"));
  }
  if (k < 1) return absl::InvalidArgumentError("k must be >= 1");
  indices->assign(n * k, -1);
  sq_distances->assign(n * k, 0.0f);
  if (n == 0) return absl::OkStatus();
  const int kk = static_cast<int>(std::min<std::size_t>(k, impl_->rows));
  std::vector<int> idx(n * kk, -1);
  std::vector<float> dst(n * kk, 0.0f);
  flann::Matrix<float> q(const_cast<float*>(queries), n, dim);
  flann::Matrix<int> mi(idx.data(), n, kk);
  flann::Matrix<float> md(dst.data(), n, kk);
  flann::SearchParams sp(checks);
  sp.cores = threads > 0 ? threads : omp_get_max_threads();
  impl_->index->knnSearch(q, mi, md, kk, sp);
  for (std::size_t i = 0; i < n; ++i) {
    for (int j = 0; j < kk; ++j) {
      (*indices)[i * k + j] = idx[i * kk + j];
      (*sq_distances)[i * k + j] = dst[i * kk + j];
    }
  }
  return absl::OkStatus();
}

}  // namespace mapalign
