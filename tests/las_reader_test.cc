// Tests of the LAS reader on files written here byte by byte (ground truth by construction) and on
// the recorded Autzen aerial tile.
#include "core/cloud/las_reader.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <random>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "core/cloud/io.h"
#include "tests/test_util.h"

namespace mapalign {
namespace {

struct TestPoint {
  double x, y, z;
  std::uint8_t classification;
  std::uint16_t intensity;
};

// What the tiny writer below produces; defaults give a valid LAS 1.2 format 0 file.
struct LasSpec {
  int version_minor = 2;
  int point_format = 0;
  int extra_record_bytes = 0;  // record length = format minimum + this
  int vlr_gap = 0;             // bytes between the header and the point data (stands in for VLRs)
  bool legacy_count = true;    // 1.4 only: false writes 0 there and the count at offset 247
  Eigen::Vector3d scale{0.01, 0.01, 0.01};
  Eigen::Vector3d offset{0.0, 0.0, 0.0};
};

constexpr int kMinRecordLength[] = {20, 28, 26, 34, 57, 63, 30, 36, 38, 59, 67};

template <typename T>
void Put(std::vector<std::uint8_t>& buf, std::size_t at, T value) {
  std::memcpy(buf.data() + at, &value, sizeof(T));  // the test hosts are little-endian
}

std::vector<std::uint8_t> MakeLas(const LasSpec& spec, const std::vector<TestPoint>& points) {
  const std::size_t header_size = spec.version_minor == 2   ? 227
                                  : spec.version_minor == 3 ? 235
                                                            : 375;
  const std::size_t record = kMinRecordLength[spec.point_format] + spec.extra_record_bytes;
  const std::size_t data_at = header_size + spec.vlr_gap;
  // 0xAB everywhere else, so a reader that ignores the stride or a field offset sees garbage.
  std::vector<std::uint8_t> buf(data_at + record * points.size(), 0xAB);
  std::fill(buf.begin(), buf.begin() + static_cast<std::ptrdiff_t>(header_size), 0);
  std::memcpy(buf.data(), "LASF", 4);
  buf[24] = 1;
  buf[25] = static_cast<std::uint8_t>(spec.version_minor);
  Put<std::uint16_t>(buf, 94, static_cast<std::uint16_t>(header_size));
  Put<std::uint32_t>(buf, 96, static_cast<std::uint32_t>(data_at));
  buf[104] = static_cast<std::uint8_t>(spec.point_format);
  Put<std::uint16_t>(buf, 105, static_cast<std::uint16_t>(record));
  const bool legacy = spec.legacy_count || spec.version_minor < 4;
  Put<std::uint32_t>(buf, 107, legacy ? static_cast<std::uint32_t>(points.size()) : 0u);
  Eigen::Vector3d lo = Eigen::Vector3d::Constant(1e300), hi = -lo;
  for (const TestPoint& p : points) {
    lo = lo.cwiseMin(Eigen::Vector3d(p.x, p.y, p.z));
    hi = hi.cwiseMax(Eigen::Vector3d(p.x, p.y, p.z));
  }
  for (int a = 0; a < 3; ++a) {
    Put<double>(buf, 131 + 8 * a, spec.scale[a]);
    Put<double>(buf, 155 + 8 * a, spec.offset[a]);
    Put<double>(buf, 179 + 16 * a, hi[a]);
    Put<double>(buf, 187 + 16 * a, lo[a]);
  }
  if (spec.version_minor >= 4) Put<std::uint64_t>(buf, 247, points.size());

  for (std::size_t i = 0; i < points.size(); ++i) {
    const TestPoint& p = points[i];
    const std::size_t at = data_at + i * record;
    const double xyz[3] = {p.x, p.y, p.z};
    for (int a = 0; a < 3; ++a) {
      Put<std::int32_t>(
          buf, at + 4 * a,
          static_cast<std::int32_t>(std::llround((xyz[a] - spec.offset[a]) / spec.scale[a])));
    }
    Put<std::uint16_t>(buf, at + 12, p.intensity);
    buf[at + 14] = 0x09;  // return 1 of 1
    if (spec.point_format < 6) {
      // Upper bits are the synthetic/key-point/withheld flags: set them to test the 5-bit mask.
      buf[at + 15] = static_cast<std::uint8_t>((p.classification & 0x1F) | 0xE0);
    } else {
      buf[at + 15] = 0xFF;  // classification flags, scanner channel, scan direction, edge
      buf[at + 16] = p.classification;
    }
  }
  return buf;
}

std::vector<TestPoint> SamplePoints(int n, bool extended_classes) {
  std::vector<TestPoint> points;
  for (int i = 0; i < n; ++i) {
    const auto cls = static_cast<std::uint8_t>(extended_classes ? 2 + 19 * i : (2 + 7 * i) % 32);
    points.push_back({-12.34 + 1.01 * i, 56.78 - 0.5 * i, 0.01 * i * i, cls,
                      static_cast<std::uint16_t>(1000 + 17 * i)});
  }
  return points;
}

void ExpectPoints(const LasPoints& las, const std::vector<TestPoint>& expected,
                  const LasSpec& spec) {
  ASSERT_EQ(las.xyz.size(), expected.size());
  ASSERT_EQ(las.classification.size(), expected.size());
  ASSERT_EQ(las.intensity.size(), expected.size());
  for (std::size_t i = 0; i < expected.size(); ++i) {
    const TestPoint& p = expected[i];
    // Integer quantisation loses at most half a scale step.
    EXPECT_NEAR(las.xyz[i].x(), p.x, 0.5 * spec.scale.x() + 1e-9) << i;
    EXPECT_NEAR(las.xyz[i].y(), p.y, 0.5 * spec.scale.y() + 1e-9) << i;
    EXPECT_NEAR(las.xyz[i].z(), p.z, 0.5 * spec.scale.z() + 1e-9) << i;
    const int expected_class = spec.point_format < 6 ? (p.classification & 0x1F) : p.classification;
    EXPECT_EQ(las.classification[i], expected_class) << i;
    EXPECT_EQ(las.intensity[i], p.intensity) << i;
  }
}

absl::StatusOr<LasPoints> Parse(const std::vector<std::uint8_t>& buf) {
  return ParseLas(buf.data(), buf.size());
}

struct VersionFormat {
  int minor;
  int format;
};

class LasFormatTest : public ::testing::TestWithParam<VersionFormat> {};

TEST_P(LasFormatTest, ReadsCoordinatesClassesAndIntensity) {
  LasSpec spec;
  spec.version_minor = GetParam().minor;
  spec.point_format = GetParam().format;
  const auto points = SamplePoints(9, spec.point_format >= 6);
  const auto buf = MakeLas(spec, points);
  absl::StatusOr<LasPoints> las = Parse(buf);
  ASSERT_TRUE(las.ok()) << las.status();
  EXPECT_EQ(las->header.version_major, 1);
  EXPECT_EQ(las->header.version_minor, spec.version_minor);
  EXPECT_EQ(las->header.point_format, spec.point_format);
  EXPECT_EQ(las->header.point_record_length, kMinRecordLength[spec.point_format]);
  EXPECT_EQ(las->header.point_count, points.size());
  EXPECT_DOUBLE_EQ(las->header.min.x(), -12.34);
  EXPECT_DOUBLE_EQ(las->header.max.y(), 56.78);
  ExpectPoints(*las, points, spec);
}

INSTANTIATE_TEST_SUITE_P(VersionsAndFormats, LasFormatTest,
                         ::testing::Values(VersionFormat{2, 0}, VersionFormat{2, 1},
                                           VersionFormat{2, 2}, VersionFormat{2, 3},
                                           VersionFormat{3, 1}, VersionFormat{3, 4},
                                           VersionFormat{3, 5}, VersionFormat{4, 0},
                                           VersionFormat{4, 3}, VersionFormat{4, 6},
                                           VersionFormat{4, 7}, VersionFormat{4, 8},
                                           VersionFormat{4, 9}, VersionFormat{4, 10}),
                         [](const ::testing::TestParamInfo<VersionFormat>& info) {
                           return "v1_" + std::to_string(info.param.minor) + "_format" +
                                  std::to_string(info.param.format);
                         });

TEST(LasReaderTest, UsesRecordLengthAsStrideAndOffsetToPoints) {
  LasSpec spec;
  spec.point_format = 3;
  spec.extra_record_bytes = 13;  // "extra bytes" records
  spec.vlr_gap = 54;
  const auto points = SamplePoints(7, false);
  absl::StatusOr<LasPoints> las = Parse(MakeLas(spec, points));
  ASSERT_TRUE(las.ok()) << las.status();
  EXPECT_EQ(las->header.point_record_length, 34 + 13);
  EXPECT_EQ(las->header.offset_to_points, 227u + 54u);
  ExpectPoints(*las, points, spec);
}

TEST(LasReaderTest, AppliesScaleAndOffset) {
  LasSpec spec;
  spec.version_minor = 4;
  spec.point_format = 6;
  spec.scale = {0.001, 0.002, 0.0005};
  spec.offset = {636000.0, 849000.0, -100.0};
  const std::vector<TestPoint> points = {{636012.345, 849123.456, -95.5, 2, 7},
                                         {636999.999, 849000.002, 10.0, 6, 8}};
  absl::StatusOr<LasPoints> las = Parse(MakeLas(spec, points));
  ASSERT_TRUE(las.ok()) << las.status();
  EXPECT_NEAR(las->xyz[0].x(), 636012.345, 1e-6);
  EXPECT_NEAR(las->xyz[0].y(), 849123.456, 1e-6);
  EXPECT_NEAR(las->xyz[1].z(), 10.0, 1e-6);
  EXPECT_EQ(las->header.scale, spec.scale);
  EXPECT_EQ(las->header.offset, spec.offset);
}

TEST(LasReaderTest, Las14ReadsThe64BitCountWhenTheLegacyCountIsZero) {
  LasSpec spec;
  spec.version_minor = 4;
  spec.point_format = 10;
  spec.legacy_count = false;
  const auto points = SamplePoints(5, true);
  absl::StatusOr<LasPoints> las = Parse(MakeLas(spec, points));
  ASSERT_TRUE(las.ok()) << las.status();
  EXPECT_EQ(las->header.point_count, 5u);
  ExpectPoints(*las, points, spec);
}

TEST(LasReaderTest, EmptyPointDataIsValid) {
  absl::StatusOr<LasPoints> las = Parse(MakeLas(LasSpec{}, {}));
  ASSERT_TRUE(las.ok()) << las.status();
  EXPECT_TRUE(las->xyz.empty());
}

void ExpectInvalid(const std::vector<std::uint8_t>& buf, const std::string& what) {
  absl::StatusOr<LasPoints> las = Parse(buf);
  EXPECT_EQ(las.status().code(), absl::StatusCode::kInvalidArgument)
      << what << ": " << las.status();
}

TEST(LasReaderTest, EveryTruncationIsRejected) {
  LasSpec spec;
  spec.version_minor = 4;
  spec.point_format = 7;
  spec.vlr_gap = 10;
  const auto full = MakeLas(spec, SamplePoints(3, true));
  ASSERT_TRUE(Parse(full).ok());
  for (std::size_t n = 0; n < full.size(); ++n) {
    // A copy of exactly n bytes, so reading past it is caught by sanitizers (the fuzz build).
    const std::vector<std::uint8_t> prefix(full.begin(), full.begin() + static_cast<long>(n));
    ExpectInvalid(prefix, "prefix of " + std::to_string(n) + " bytes");
  }
  EXPECT_EQ(ParseLas(nullptr, 0).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(LasReaderTest, RejectsBadSignature) {
  auto buf = MakeLas(LasSpec{}, SamplePoints(2, false));
  std::memcpy(buf.data(), "LASG", 4);
  ExpectInvalid(buf, "bad signature");
}

TEST(LasReaderTest, RejectsCompressedLaz) {
  for (std::uint8_t bits : {0x80, 0x40, 0xC0}) {
    LasSpec spec;
    spec.point_format = 3;
    auto buf = MakeLas(spec, SamplePoints(2, false));
    buf[104] |= bits;
    absl::StatusOr<LasPoints> las = Parse(buf);
    EXPECT_EQ(las.status().code(), absl::StatusCode::kInvalidArgument);
    EXPECT_NE(las.status().message().find("compressed LAZ is not supported"), std::string::npos)
        << las.status();
  }
}

TEST(LasReaderTest, RejectsInconsistentHeaders) {
  const auto good = MakeLas(LasSpec{}, SamplePoints(4, false));
  ASSERT_TRUE(Parse(good).ok());
  auto mutate = [&good](auto change) {
    auto buf = good;
    change(buf);
    return buf;
  };
  ExpectInvalid(mutate([](auto& b) { b[24] = 2; }), "version 2.2");
  ExpectInvalid(mutate([](auto& b) { b[25] = 1; }), "version 1.1");
  ExpectInvalid(mutate([](auto& b) { b[25] = 5; }), "version 1.5");
  ExpectInvalid(mutate([](auto& b) { b[104] = 11; }), "point format 11");
  ExpectInvalid(mutate([](auto& b) { Put<std::uint16_t>(b, 105, 19); }), "record too short");
  ExpectInvalid(mutate([](auto& b) { Put<std::uint16_t>(b, 105, 0); }), "record length 0");
  ExpectInvalid(mutate([](auto& b) { Put<std::uint16_t>(b, 94, 100); }), "header too small");
  ExpectInvalid(mutate([](auto& b) { Put<std::uint16_t>(b, 94, 60000); }), "header past end");
  ExpectInvalid(mutate([](auto& b) { Put<std::uint32_t>(b, 96, 200); }), "points in header");
  ExpectInvalid(mutate([](auto& b) { Put<std::uint32_t>(b, 96, 0xFFFFFFF0u); }), "points past end");
  ExpectInvalid(mutate([](auto& b) { Put<std::uint32_t>(b, 107, 5); }), "one point too many");
  ExpectInvalid(mutate([](auto& b) { Put<std::uint32_t>(b, 107, 0xFFFFFFFFu); }), "huge count");
  ExpectInvalid(mutate([](auto& b) { Put<double>(b, 139, 0.0); }), "zero scale");
  ExpectInvalid(mutate([](auto& b) { Put<double>(b, 171, NAN); }), "NaN offset");

  LasSpec spec14;
  spec14.version_minor = 4;
  spec14.point_format = 6;
  spec14.legacy_count = false;
  auto buf = MakeLas(spec14, SamplePoints(4, true));
  Put<std::uint64_t>(buf, 247, 0x8000000000000001ULL);  // would overflow count * record length
  ExpectInvalid(buf, "huge 64-bit count");
}

TEST(LasReaderTest, GarbageNeverCrashes) {
  std::mt19937 rng(7);
  std::uniform_int_distribution<int> byte(0, 255);
  const auto good = MakeLas(LasSpec{}, SamplePoints(4, false));
  for (int trial = 0; trial < 2000; ++trial) {
    std::vector<std::uint8_t> buf(static_cast<std::size_t>(byte(rng)) * 2);
    for (auto& b : buf) b = static_cast<std::uint8_t>(byte(rng));
    ExpectInvalid(buf, "random bytes");
    // Random single-byte corruptions of a valid file: any outcome but a crash is acceptable.
    auto corrupt = good;
    for (int k = 0; k < 4; ++k) {
      corrupt[static_cast<std::size_t>(rng() % corrupt.size())] =
          static_cast<std::uint8_t>(byte(rng));
    }
    absl::StatusOr<LasPoints> las = Parse(corrupt);
    if (las.ok()) {
      EXPECT_EQ(las->xyz.size(), las->header.point_count);
    } else {
      EXPECT_EQ(las.status().code(), absl::StatusCode::kInvalidArgument) << las.status();
    }
  }
}

// A per-test temporary directory (tests of several engineers share /tmp).
class LasFileTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = std::filesystem::temp_directory_path() /
           ("mapalign_las_" + std::to_string(::getpid()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    std::filesystem::create_directories(dir_);
  }
  void TearDown() override { std::filesystem::remove_all(dir_); }

  std::string Write(const std::string& name, const std::vector<std::uint8_t>& bytes) {
    const std::string path = (dir_ / name).string();
    std::ofstream(path, std::ios::binary)
        .write(reinterpret_cast<const char*>(bytes.data()), static_cast<long>(bytes.size()));
    return path;
  }

  std::filesystem::path dir_;
};

TEST_F(LasFileTest, ReadLasReadsAFileAndReportsMissingOnes) {
  LasSpec spec;
  spec.version_minor = 3;
  spec.point_format = 1;
  const auto points = SamplePoints(6, false);
  absl::StatusOr<LasPoints> las = ReadLas(Write("a.las", MakeLas(spec, points)));
  ASSERT_TRUE(las.ok()) << las.status();
  ExpectPoints(*las, points, spec);

  EXPECT_EQ(ReadLas((dir_ / "missing.las").string()).status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(ReadLas(Write("empty.las", {})).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(ReadLas(dir_.string()).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST_F(LasFileTest, LoadCloudRecentresFarCoordinatesInDouble) {
  LasSpec spec;
  spec.point_format = 1;
  spec.scale = {0.001, 0.001, 0.001};
  spec.offset = {500000.0, 4000000.0, 0.0};
  // 1 mm apart: float would lose this at 4e6 m (its step there is 0.5 m).
  const std::vector<TestPoint> points = {{500000.001, 4000000.002, 100.003, 2, 0},
                                         {500000.002, 4000000.003, 100.004, 2, 0},
                                         {500010.000, 4000020.000, 101.000, 5, 0}};
  const std::string path = Write("far.LAS", MakeLas(spec, points));  // upper-case extension
  absl::StatusOr<LoadedCloud> loaded = LoadCloud(path);
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  // The bbox centre (500005.0005, 4000010.0015, 100.5015) rounded to whole metres.
  EXPECT_EQ(loaded->offset, Eigen::Vector3d(500005.0, 4000010.0, 101.0));
  ASSERT_EQ(loaded->cloud->size(), 3u);
  EXPECT_EQ(loaded->points_read, 3u);
  EXPECT_EQ(loaded->dropped_nonfinite, 0u);
  for (std::size_t i = 0; i < points.size(); ++i) {
    const Eigen::Vector3d back =
        (*loaded->cloud)[i].getVector3fMap().cast<double>() + loaded->offset;
    EXPECT_NEAR(back.x(), points[i].x, 1e-5);
    EXPECT_NEAR(back.y(), points[i].y, 1e-5);
    EXPECT_NEAR(back.z(), points[i].z, 1e-5);
  }
  // Near the origin nothing is recentred.
  spec.offset.setZero();
  const std::vector<TestPoint> near = {{1.0, 2.0, 3.0, 2, 0}, {5.0, 6.0, 7.0, 2, 0}};
  absl::StatusOr<LoadedCloud> local = LoadCloud(Write("near.las", MakeLas(spec, near)));
  ASSERT_TRUE(local.ok()) << local.status();
  EXPECT_EQ(local->offset, Eigen::Vector3d::Zero());
  EXPECT_NEAR((*local->cloud)[1].x, 5.0f, 1e-6f);
}

TEST_F(LasFileTest, LoadCloudConvertsFeet) {
  LasSpec spec;
  spec.point_format = 0;
  const std::vector<TestPoint> points = {{10.0, -20.0, 30.0, 2, 0}, {0.0, 0.0, 1.0, 2, 0}};
  const std::string path = Write("feet.las", MakeLas(spec, points));
  LoadOptions options;
  options.las_units = LengthUnit::kFeet;
  absl::StatusOr<LoadedCloud> loaded = LoadCloud(path, options);
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  EXPECT_NEAR((*loaded->cloud)[0].x, 3.048f, 1e-5f);
  EXPECT_NEAR((*loaded->cloud)[0].y, -6.096f, 1e-5f);
  EXPECT_NEAR((*loaded->cloud)[0].z, 9.144f, 1e-5f);
  EXPECT_NEAR((*loaded->cloud)[1].z, 0.3048f, 1e-6f);

  EXPECT_EQ(LoadCloud(Write("none.las", MakeLas(spec, {}))).status().code(),
            absl::StatusCode::kInvalidArgument);
  auto compressed = MakeLas(spec, points);
  compressed[104] |= 0x80;
  EXPECT_EQ(LoadCloud(Write("c.las", compressed)).status().code(),
            absl::StatusCode::kInvalidArgument);
}

std::string AutzenPath() { return testing::DataDir() + "/aerial/autzen_trim.las"; }

TEST(AutzenTest, HeaderCountAndClasses) {
  MAPALIGN_REQUIRE_DATA(AutzenPath());
  absl::StatusOr<LasPoints> las = ReadLas(AutzenPath());
  ASSERT_TRUE(las.ok()) << las.status();
  EXPECT_EQ(las->header.version_major, 1);
  EXPECT_EQ(las->header.version_minor, 2);
  EXPECT_EQ(las->header.point_format, 3);
  EXPECT_EQ(las->header.point_count, 110000u);
  ASSERT_EQ(las->xyz.size(), 110000u);
  const std::size_t ground = static_cast<std::size_t>(
      std::count(las->classification.begin(), las->classification.end(), 2));
  EXPECT_GT(ground, 1000u);
  EXPECT_LT(ground, 110000u);
  // Every point inside the header's bounding box (up to one scale step) around (636000, 849000) ft.
  for (const Eigen::Vector3d& p : las->xyz) {
    ASSERT_TRUE((p.array() >= las->header.min.array() - 0.01).all()) << p.transpose();
    ASSERT_TRUE((p.array() <= las->header.max.array() + 0.01).all()) << p.transpose();
  }
  EXPECT_NEAR(las->header.min.x(), 636000.0, 100.0);
  EXPECT_NEAR(las->header.min.y(), 849000.0, 100.0);
}

TEST(AutzenTest, LoadCloudInFeetGivesMetricExtentAndOffset) {
  MAPALIGN_REQUIRE_DATA(AutzenPath());
  LoadOptions options;
  options.las_units = LengthUnit::kFeet;
  absl::StatusOr<LoadedCloud> loaded = LoadCloud(AutzenPath(), options);
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  EXPECT_EQ(loaded->points_read, 110000u);
  EXPECT_EQ(loaded->dropped_nonfinite, 0u);
  ASSERT_EQ(loaded->cloud->size(), 110000u);
  Eigen::Vector3f lo = Eigen::Vector3f::Constant(1e30f), hi = -lo;
  for (const PointT& p : *loaded->cloud) {
    lo = lo.cwiseMin(p.getVector3fMap());
    hi = hi.cwiseMax(p.getVector3fMap());
  }
  const Eigen::Vector3f extent = hi - lo;
  EXPECT_NEAR(extent.x(), 359.0f, 1.0f);
  EXPECT_NEAR(extent.y(), 172.0f, 1.0f);
  EXPECT_NEAR(extent.z(), 35.0f, 1.0f);
  // Recentred: the local cloud straddles the origin and the offset is the centre in metres.
  EXPECT_LT((0.5f * (lo + hi)).norm(), 1.0f);
  EXPECT_NEAR(loaded->offset.x(), 636590.5 * 0.3048, 1.0);
  EXPECT_NEAR(loaded->offset.y(), 849216.5 * 0.3048, 1.0);
  EXPECT_EQ(loaded->offset, loaded->offset.array().round().matrix());
}

}  // namespace
}  // namespace mapalign
