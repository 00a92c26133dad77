// Hashes and counter-based random streams shared by core, the wire and the files mapalign writes:
// FNV-1a 64 (the checksum of the wire contract, proto/mapalign/v1/mapalign.proto, and of the map
// index and fused-map files) and splitmix64 (Steele, Lea, Flood, "Fast splittable pseudorandom
// number generators", OOPSLA 2014).
#pragma once

#include <cstddef>
#include <cstdint>

namespace mapalign {

inline constexpr std::uint64_t kFnv1a64Offset = 14695981039346656037ULL;
inline constexpr std::uint64_t kFnv1a64Prime = 1099511628211ULL;

/// FNV-1a 64 of `size` bytes at `data`, continuing from `h` (start: kFnv1a64Offset).
inline std::uint64_t Fnv1a64(const void* data, std::size_t size, std::uint64_t h = kFnv1a64Offset) {
  const auto* p = static_cast<const unsigned char*>(data);
  for (std::size_t i = 0; i < size; ++i) {
    h ^= p[i];
    h *= kFnv1a64Prime;
  }
  return h;
}

/// The splitmix64 finaliser: a bijective 64-bit mixer, so that a value depends on its key only
/// (not on which thread draws it).
inline std::uint64_t SplitMix64(std::uint64_t x) {
  x += 0x9e3779b97f4a7c15ULL;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ULL;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebULL;
  return x ^ (x >> 31);
}

/// The splitmix64 generator from `state`: small, seedable, identical on every platform.
class SplitMixStream {
 public:
  explicit SplitMixStream(std::uint64_t state) : state_(state) {}
  /// The next 64 random bits.
  std::uint64_t Next() {
    const std::uint64_t out = SplitMix64(state_);
    state_ += 0x9e3779b97f4a7c15ULL;
    return out;
  }
  /// Uniform in [0, n) by Lemire's multiply-shift on the high 32 bits (bias < n / 2^32).
  std::uint32_t Below(std::uint32_t n) {
    return static_cast<std::uint32_t>(((Next() >> 32) * static_cast<std::uint64_t>(n)) >> 32);
  }

 private:
  std::uint64_t state_;
};

}  // namespace mapalign
