// libFuzzer target: point-chunk assembly (PointStreamReceiver in proto/convert) as a hostile
// client drives it. Input: 8 bytes point count, 8 bytes checksum, 1 byte flags, then chunks, each
// a 2-byte little-endian length and that many bytes (the last one takes what is left).
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <string_view>
#include <vector>

#include "proto/convert.h"

namespace {

std::uint64_t Take64(const std::uint8_t*& p, std::size_t& n) {
  std::uint64_t v = 0;
  const std::size_t k = n < 8 ? n : 8;
  std::memcpy(&v, p, k);
  p += k;
  n -= k;
  return v;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::uint8_t* p = data;
  std::size_t n = size;
  const std::uint64_t count = Take64(p, n);
  const std::uint64_t checksum = Take64(p, n);
  std::uint8_t flags = 0;
  if (n > 0) {
    flags = *p++;
    --n;
  }
  std::vector<std::string_view> chunks;
  std::uint64_t true_sum = mapalign::wire::kFnv1a64Offset;
  while (n > 0) {
    std::size_t len = n;
    if (n >= 2) {
      len = static_cast<std::size_t>(p[0]) | (static_cast<std::size_t>(p[1]) << 8);
      p += 2;
      n -= 2;
      if (len > n) len = n;
    }
    chunks.emplace_back(reinterpret_cast<const char*>(p), len);
    true_sum = mapalign::wire::Fnv1a64(chunks.back(), true_sum);
    p += len;
    n -= len;
  }
  mapalign::v1::CloudHeader h;
  // Small counts mostly (so that streams can complete), occasionally any 64-bit value.
  h.set_point_count((count >> 63) != 0 ? count : count % 4096);
  h.set_layout(static_cast<mapalign::v1::PointLayout>(flags & 3));
  // Flag bit 2: the true checksum, so that Finish gets past it to the geometry checks.
  h.set_checksum_fnv1a64((flags & 4) != 0 ? true_sum : checksum);
  mapalign::wire::StreamLimits limits;
  limits.max_points = 100000;
  limits.max_chunks = 64;
  limits.require_area = (flags & 8) != 0;
  auto r = mapalign::wire::PointStreamReceiver::Start(h, limits);
  if (!r.ok()) return 0;
  for (std::string_view c : chunks) {
    if (!r->Add(c).ok()) return 0;
  }
  std::size_t dropped = 0;
  auto cloud = r->Finish(&dropped);
  // A finished cloud holds exactly the announced points, less the dropped non-finite ones.
  if (cloud.ok() && (*cloud)->size() + dropped != h.point_count()) __builtin_trap();
  return 0;
}
