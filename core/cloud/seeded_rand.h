// A per-thread replacement for the C library's rand() while a scope is alive. FLANN's k-means++
// tree build draws from rand(), whose state is global: any other thread that calls rand() or
// random() meanwhile (seen in the server, whose gRPC threads run while a map is indexed) changes
// the tree, and with it the correspondences. Every executable that links core is linked with
// -Wl,--wrap=rand (core/CMakeLists.txt), so the rand() calls compiled into our code come here.
#pragma once

#include <cstdint>

namespace mapalign {

/// While alive, rand() called on this thread returns the values of a std::mt19937 seeded with
/// `seed` (scaled to [0, RAND_MAX]); other threads and other scopes are unaffected. Not nestable.
class ScopedSeededRand {
 public:
  explicit ScopedSeededRand(std::uint32_t seed);
  ~ScopedSeededRand();
  ScopedSeededRand(const ScopedSeededRand&) = delete;
  ScopedSeededRand& operator=(const ScopedSeededRand&) = delete;
};

}  // namespace mapalign
