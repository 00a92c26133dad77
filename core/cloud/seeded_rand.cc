#include "core/cloud/seeded_rand.h"

#include <cstdlib>
#include <random>

namespace {
thread_local std::mt19937* tls_rng = nullptr;
}  // namespace

// The linker's --wrap=rand sends our objects' rand() here and keeps the original as __real_rand.
extern "C" int __real_rand(void);
extern "C" int __wrap_rand(void) {
  if (tls_rng != nullptr) {
    return static_cast<int>((*tls_rng)() % (static_cast<std::uint64_t>(RAND_MAX) + 1u));
  }
  return __real_rand();
}

namespace mapalign {

ScopedSeededRand::ScopedSeededRand(std::uint32_t seed) { tls_rng = new std::mt19937(seed); }

ScopedSeededRand::~ScopedSeededRand() {
  delete tls_rng;
  tls_rng = nullptr;
}

}  // namespace mapalign
