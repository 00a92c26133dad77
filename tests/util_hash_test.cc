// Tests of core/util/hash.h: FNV-1a 64 against its published test vectors, the map content hash
// as the FNV-1a of the point bytes that map_index.h and the proto promise, and the splitmix64
// stream against its reference output.
#include <gtest/gtest.h>

#include <cstdint>
#include <cstring>
#include <string>

#include "core/cloud/cloud_types.h"
#include "core/pipeline/map_index.h"
#include "core/util/hash.h"

namespace mapalign {
namespace {

TEST(Fnv1a64Test, PublishedVectors) {
  EXPECT_EQ(Fnv1a64(nullptr, 0), 0xcbf29ce484222325ULL);  // the offset basis
  EXPECT_EQ(Fnv1a64("a", 1), 0xaf63dc4c8601ec8cULL);
  EXPECT_EQ(Fnv1a64("foobar", 6), 0x85944171f73967e8ULL);
  // Continuing from a prefix equals hashing the whole.
  EXPECT_EQ(Fnv1a64("bar", 3, Fnv1a64("foo", 3)), Fnv1a64("foobar", 6));
}

TEST(Fnv1a64Test, MapContentHashIsTheFnv1aOfThePointBytes) {
  Cloud cloud;
  cloud.push_back(PointT(1.0f, 2.0f, 3.0f));
  cloud.push_back(PointT(-4.5f, 0.25f, 1e3f));
  const float xyz[6] = {1.0f, 2.0f, 3.0f, -4.5f, 0.25f, 1e3f};
  unsigned char bytes[sizeof(xyz)];
  std::memcpy(bytes, xyz, sizeof(xyz));
  EXPECT_EQ(MapIndex::HashCloud(cloud), Fnv1a64(bytes, sizeof(bytes)));
  EXPECT_EQ(MapIndex::HashCloud(Cloud()), kFnv1a64Offset);
}

TEST(SplitMixTest, ReferenceOutput) {
  // splitmix64 seeded with 0 (the reference implementation's first outputs).
  SplitMixStream s(0);
  EXPECT_EQ(s.Next(), 0xe220a8397b1dcdafULL);
  EXPECT_EQ(s.Next(), 0x6e789e6aa1b965f4ULL);
  EXPECT_EQ(s.Next(), 0x06c45d188009454fULL);
  EXPECT_EQ(SplitMix64(0), 0xe220a8397b1dcdafULL);
  for (int i = 0; i < 1000; ++i) EXPECT_LT(s.Below(7), 7u);
}

}  // namespace
}  // namespace mapalign
