// Tests of LoadCloud / SavePcd / RemoveNonFinite on files written here and on recorded PLY/PCD
// data.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <limits>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "core/cloud/io.h"
#include "tests/test_util.h"

namespace mapalign {
namespace {

constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();
constexpr float kInf = std::numeric_limits<float>::infinity();

Cloud MakeCloud(const std::vector<Eigen::Vector3f>& points) {
  Cloud cloud;
  for (const Eigen::Vector3f& p : points) cloud.push_back(PointT(p.x(), p.y(), p.z()));
  return cloud;
}

// A per-test temporary directory (tests of several engineers share /tmp).
class CloudIoTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = std::filesystem::temp_directory_path() /
           ("mapalign_io_" + std::to_string(::getpid()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    std::filesystem::create_directories(dir_);
  }
  void TearDown() override { std::filesystem::remove_all(dir_); }

  std::string Path(const std::string& name) const { return (dir_ / name).string(); }

  std::string WriteText(const std::string& name, const std::string& text) const {
    std::ofstream(Path(name), std::ios::binary) << text;
    return Path(name);
  }

  std::filesystem::path dir_;
};

TEST_F(CloudIoTest, PcdRoundTripIsExact) {
  const Cloud cloud = MakeCloud({{1.5f, -2.25f, 3.125f}, {1e-3f, 4e4f, -7.0f}, {0, 0, 0}});
  ASSERT_TRUE(SavePcd(Path("a.pcd"), cloud).ok());
  absl::StatusOr<LoadedCloud> loaded = LoadCloud(Path("a.pcd"));
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  EXPECT_EQ(loaded->points_read, 3u);
  EXPECT_EQ(loaded->dropped_nonfinite, 0u);
  EXPECT_EQ(loaded->offset, Eigen::Vector3d::Zero());
  ASSERT_EQ(loaded->cloud->size(), 3u);
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    EXPECT_EQ((*loaded->cloud)[i].getVector3fMap(), cloud[i].getVector3fMap()) << i;
  }
  // Binary, as documented.
  std::ifstream in(Path("a.pcd"));
  const std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  EXPECT_NE(text.find("DATA binary\n"), std::string::npos);
}

TEST_F(CloudIoTest, ExtensionIsCaseInsensitive) {
  const Cloud cloud = MakeCloud({{1, 2, 3}});
  ASSERT_TRUE(SavePcd(Path("UPPER.PCD"), cloud).ok());
  absl::StatusOr<LoadedCloud> loaded = LoadCloud(Path("UPPER.PCD"));
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  EXPECT_EQ(loaded->cloud->size(), 1u);
}

TEST_F(CloudIoTest, NonFinitePointsAreDroppedAndCounted) {
  const Cloud cloud =
      MakeCloud({{1, 2, 3}, {kNaN, 0, 0}, {4, 5, 6}, {0, kInf, 0}, {0, 0, -kInf}, {7, 8, 9}});
  ASSERT_TRUE(SavePcd(Path("nan.pcd"), cloud).ok());
  absl::StatusOr<LoadedCloud> loaded = LoadCloud(Path("nan.pcd"));
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  EXPECT_EQ(loaded->points_read, 6u);
  EXPECT_EQ(loaded->dropped_nonfinite, 3u);
  ASSERT_EQ(loaded->cloud->size(), 3u);
  EXPECT_EQ((*loaded->cloud)[1].getVector3fMap(), Eigen::Vector3f(4, 5, 6));
  EXPECT_TRUE(loaded->cloud->is_dense);

  ASSERT_TRUE(SavePcd(Path("allnan.pcd"), MakeCloud({{kNaN, 0, 0}, {0, kNaN, 0}})).ok());
  absl::StatusOr<LoadedCloud> none = LoadCloud(Path("allnan.pcd"));
  EXPECT_EQ(none.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(none.status().message().find("no finite points"), std::string::npos) << none.status();
}

TEST(RemoveNonFiniteTest, KeepsOrderAndCounts) {
  Cloud cloud = MakeCloud({{kNaN, kNaN, kNaN}, {1, 1, 1}, {2, kInf, 2}, {3, 3, 3}});
  cloud.is_dense = false;
  std::size_t dropped = 99;
  CloudPtr out = RemoveNonFinite(cloud, &dropped);
  EXPECT_EQ(dropped, 2u);
  ASSERT_EQ(out->size(), 2u);
  EXPECT_EQ(out->width, 2u);
  EXPECT_EQ(out->height, 1u);
  EXPECT_TRUE(out->is_dense);
  EXPECT_EQ((*out)[0].x, 1.0f);
  EXPECT_EQ((*out)[1].x, 3.0f);
  EXPECT_EQ(RemoveNonFinite(Cloud())->size(), 0u);  // dropped is optional
}

TEST_F(CloudIoTest, AsciiPlyWithDoubleVerticesAndNaN) {
  // Double-precision and NaN vertices, as some exporters write them; faces are ignored.
  const std::string path = WriteText("mesh.ply",
                                     "ply\nformat ascii 1.0\nelement vertex 4\n"
                                     "property double x\nproperty double y\nproperty double z\n"
                                     "property uchar red\n"
                                     "element face 1\nproperty list uchar int vertex_indices\n"
                                     "end_header\n"
                                     "0.5 1.5 2.5 255\n-1 -2 -3 0\nnan 0 0 1\n10 20 30 2\n"
                                     "3 0 1 3\n");
  absl::StatusOr<LoadedCloud> loaded = LoadCloud(path);
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  EXPECT_EQ(loaded->points_read, 4u);
  EXPECT_EQ(loaded->dropped_nonfinite, 1u);
  ASSERT_EQ(loaded->cloud->size(), 3u);
  EXPECT_EQ((*loaded->cloud)[0].getVector3fMap(), Eigen::Vector3f(0.5f, 1.5f, 2.5f));
  EXPECT_EQ((*loaded->cloud)[2].getVector3fMap(), Eigen::Vector3f(10, 20, 30));
}

TEST_F(CloudIoTest, PlyWithAListPropertyInTheVertexElementIsInvalid) {
  // tests/fuzz/corpus/fuzz_ply/regress_vertex_list_assert.ply, which fuzz_ply found: PCL 1.13's
  // PLY reader aborts (assert(false)) on a list property among the vertex properties; the header
  // check refuses the file first.
  const std::string regress = std::string(
      "ply\n"
      "format binary_little_endian 1.0\n"
      "element vertex 2\n"
      "property double x\n"
      "property double O\n"
      "property double z\n"
      "przperty uchar red\n"
      "l temneeface 1\n"
      "property list uchar int vertex_indices\n"
      "end_header\n"
      "\x00\x00\x00\x00\x00\x00\xf0\x3f\x00\x00\x00\x00\x00\x00\x00\x40"
      "\x00\x00\x00\x00\x00\x00\x08\x40\x09\x00\x00\x00\x00\x00\x00\x10"
      "\x40\x00\x00\x00\x00\x00\x00\x14\x40\x00\x00\x00\x00\x00\x00\x18"
      "\x40\x09\x03\x00\x00\x00\x00\x01\x00\x00\x00\x00\x00\x00\x00",
      254);  // the whole file, NULs included
  // The same defect, minimal and in ASCII.
  const std::string minimal =
      "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
      "property float z\nproperty list uchar int idx\nend_header\n1 2 3 1 0\n";
  for (const auto& [name, text] :
       {std::pair<std::string, std::string>{"regress.ply", regress}, {"minimal.ply", minimal}}) {
    std::ofstream(Path(name), std::ios::binary) << text;
    absl::StatusOr<LoadedCloud> loaded = LoadCloud(Path(name));
    EXPECT_EQ(loaded.status().code(), absl::StatusCode::kInvalidArgument) << name;
  }
}

TEST_F(CloudIoTest, MissingFileIsNotFound) {
  for (const char* name : {"nope.pcd", "nope.ply", "nope.las", "nope.xyz"}) {
    absl::StatusOr<LoadedCloud> loaded = LoadCloud(Path(name));
    EXPECT_EQ(loaded.status().code(), absl::StatusCode::kNotFound) << name;
  }
}

TEST_F(CloudIoTest, UnknownExtensionIsInvalid) {
  for (const char* name : {"cloud.xyz", "cloud.txt", "cloud", "cloud.pcd.bak"}) {
    const std::string path = WriteText(name, "1 2 3\n");
    absl::StatusOr<LoadedCloud> loaded = LoadCloud(path);
    EXPECT_EQ(loaded.status().code(), absl::StatusCode::kInvalidArgument) << name;
  }
}

TEST_F(CloudIoTest, CorruptAndEmptyFilesAreInvalidWithThePath) {
  const std::vector<std::pair<std::string, std::string>> files = {
      {"empty.pcd", ""},
      {"empty.ply", ""},
      {"empty.las", ""},
      {"garbage.pcd", "this is not a point cloud\n\x01\x02\x03"},
      {"garbage.ply", "ply\nformat nonsense\n"},
      {"garbage.las", std::string(400, 'x')},
      {"truncated.pcd",
       "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 1000\nHEIGHT 1\n"
       "POINTS 1000\nDATA binary\n\x01\x02\x03\x04"},
      {"noxyz.pcd",
       "VERSION 0.7\nFIELDS a b\nSIZE 4 4\nTYPE F F\nCOUNT 1 1\nWIDTH 2\nHEIGHT 1\n"
       "POINTS 2\nDATA ascii\n1 2\n3 4\n"},
      // Headers that crash PCL 1.13's own reader.
      {"nofields.pcd", "VERSION 0.7\nDATA ascii\n1\n"},
      {"emptyfields.pcd", "FIELDS\nDATA ascii\n"},
      {"nosize.pcd",
       "VEMSION M.7\nFIELDS x y z\n4 4\nTYPE F A F\nCOU3T 1 1 1\nWIDTH 6\nHEIGHT 1\n"
       "POINTS 4FDATA binary\n0123456789ab"},
      // A header whose COUNT promises gigabytes for 3 points: PCL allocates them before reading
      // (tests/fuzz/fuzz_pcd found it: out of memory).
      {"hugecount.pcd",
       "VERSION .7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1888888888 1 1\nWIDTH 3\n"
       "HEIGHT 1\nPOINTS 3\nDATA binary\n0123456789ab"},
      {"badcount.pcd",
       "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 2\nHEIGHT 3\n"
       "POINTS 1\nDATA binary\n0123456789ab"},
      // Binary data that PCL's header loop, which does not stop at DATA, reads as a FIELDS line
      // (tests/fuzz/fuzz_pcd found it: an out-of-bounds read in PCL).
      {"data_as_header.pcd",
       std::string("VERSION .7\nFIELDS x y z intensity\nSIZE 8 8 8 2\nTYPE F F F U\n"
                   "COUNT 1 1 1 1\nWIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA binary\nCOLUMNS") +
           std::string(60, '\0')},
      // A blank (spaces-only) line, at which PCL's header loop stops with no field read
      // (tests/fuzz/fuzz_pcd found it: a null dereference in PCL).
      {"blankline.pcd",
       " \nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 1\nHEIGHT 1\n"
       "POINTS 1\nDATA ascii\n1 2 3\n"},
      {"zeropoints.pcd",
       "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 0\nHEIGHT 1\n"
       "POINTS 0\nDATA ascii\n"},
  };
  for (const auto& [name, text] : files) {
    const std::string path = WriteText(name, text);
    absl::StatusOr<LoadedCloud> loaded = LoadCloud(path);
    EXPECT_EQ(loaded.status().code(), absl::StatusCode::kInvalidArgument)
        << name << ": " << loaded.status();
    EXPECT_NE(loaded.status().message().find(path), std::string::npos)
        << name << ": " << loaded.status();
  }
  EXPECT_EQ(LoadCloud(dir_.string()).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST_F(CloudIoTest, SavePcdReportsUnwritablePath) {
  const absl::Status status = SavePcd(Path("no/such/dir/a.pcd"), MakeCloud({{1, 2, 3}}));
  EXPECT_EQ(status.code(), absl::StatusCode::kInternal) << status;
}

TEST_F(CloudIoTest, RecordedPlyLoadsAndRoundTripsThroughPcd) {
  const std::string ply = testing::DataDir() + "/hdl400/target.ply";
  MAPALIGN_REQUIRE_DATA(ply);
  absl::StatusOr<LoadedCloud> loaded = LoadCloud(ply);
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  EXPECT_EQ(loaded->points_read, 69088u);  // "element vertex 69088" in its header
  EXPECT_EQ(loaded->cloud->size() + loaded->dropped_nonfinite, 69088u);
  EXPECT_EQ(loaded->offset, Eigen::Vector3d::Zero());
  // An indoor/outdoor LiDAR scan in metres: bounded, not degenerate.
  Eigen::Vector3f lo = Eigen::Vector3f::Constant(1e30f), hi = -lo;
  for (const PointT& p : *loaded->cloud) {
    lo = lo.cwiseMin(p.getVector3fMap());
    hi = hi.cwiseMax(p.getVector3fMap());
  }
  EXPECT_GT((hi - lo).minCoeff(), 1.0f);
  EXPECT_LT((hi - lo).maxCoeff(), 1000.0f);

  ASSERT_TRUE(SavePcd(Path("target.pcd"), *loaded->cloud).ok());
  absl::StatusOr<LoadedCloud> again = LoadCloud(Path("target.pcd"));
  ASSERT_TRUE(again.ok()) << again.status();
  ASSERT_EQ(again->cloud->size(), loaded->cloud->size());
  for (std::size_t i = 0; i < again->cloud->size(); i += 997) {
    EXPECT_EQ((*again->cloud)[i].getVector3fMap(), (*loaded->cloud)[i].getVector3fMap()) << i;
  }
}

TEST(RecordedPcdTest, KittiScanLoads) {
  const std::string pcd = testing::DataDir() + "/kitti00/000000.pcd";
  MAPALIGN_REQUIRE_DATA(pcd);
  absl::StatusOr<LoadedCloud> loaded = LoadCloud(pcd);
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  EXPECT_EQ(loaded->points_read, 124668u);  // "POINTS 124668" in its header
  EXPECT_EQ(loaded->cloud->size() + loaded->dropped_nonfinite, 124668u);
}

}  // namespace
}  // namespace mapalign
