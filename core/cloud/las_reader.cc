#include "core/cloud/las_reader.h"

#include <algorithm>
#include <array>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <memory>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/string_view.h"

namespace mapalign {
namespace {

// Byte offsets of the public header block (ASPRS LAS 1.4 R15, table 3; 1.2 and 1.3 are prefixes).
constexpr std::size_t kVersionMajorAt = 24;
constexpr std::size_t kVersionMinorAt = 25;
constexpr std::size_t kHeaderSizeAt = 94;
constexpr std::size_t kOffsetToPointsAt = 96;
constexpr std::size_t kPointFormatAt = 104;
constexpr std::size_t kRecordLengthAt = 105;
constexpr std::size_t kLegacyCountAt = 107;
constexpr std::size_t kScaleAt = 131;
constexpr std::size_t kOffsetAt = 155;
constexpr std::size_t kMaxMinAt = 179;  // max X, min X, max Y, min Y, max Z, min Z
constexpr std::size_t kCount64At = 247;

// Minimum header sizes per minor version: 1.3 adds the waveform offset, 1.4 the EVLR fields and
// the 64-bit counts.
constexpr std::size_t kHeaderSize12 = 227;
constexpr std::size_t kHeaderSize13 = 235;
constexpr std::size_t kHeaderSize14 = 375;

// Minimum record length of point data formats 0-10 (table of the LAS 1.4 spec).
constexpr std::array<int, 11> kMinRecordLength = {20, 28, 26, 34, 57, 63, 30, 36, 38, 59, 67};

// LASzip marks compressed point data by setting bit 7 (and bit 6 for some writers) of the format.
constexpr std::uint8_t kCompressionBits = 0xC0;

// Little-endian readers; the caller has checked that [at, at + sizeof) lies in the buffer, and
// memcpy keeps unaligned access defined.
template <typename T>
T ReadLe(const std::uint8_t* data, std::size_t at) {
  std::array<std::uint8_t, sizeof(T)> bytes;
  std::memcpy(bytes.data(), data + at, sizeof(T));
#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ == __ORDER_BIG_ENDIAN__
  std::reverse(bytes.begin(), bytes.end());
#endif
  T value;
  std::memcpy(&value, bytes.data(), sizeof(T));
  return value;
}

Eigen::Vector3d ReadVector3d(const std::uint8_t* data, std::size_t at) {
  return {ReadLe<double>(data, at), ReadLe<double>(data, at + 8), ReadLe<double>(data, at + 16)};
}

absl::Status Invalid(absl::string_view what) {
  return absl::InvalidArgumentError(absl::StrCat("LAS: ", what));
}

absl::StatusOr<LasHeader> ParseHeader(const std::uint8_t* data, std::size_t size) {
  if (size < kHeaderSize12) {
    return Invalid(absl::StrCat("truncated header (", size, " bytes)"));
  }
  if (std::memcmp(data, "LASF", 4) != 0) return Invalid("bad signature (not a LAS file)");

  LasHeader h;
  h.version_major = data[kVersionMajorAt];
  h.version_minor = data[kVersionMinorAt];
  if (h.version_major != 1 || h.version_minor < 2 || h.version_minor > 4) {
    return Invalid(absl::StrCat("unsupported version ", h.version_major, ".", h.version_minor));
  }

  const std::size_t header_size = ReadLe<std::uint16_t>(data, kHeaderSizeAt);
  const std::size_t min_header_size = h.version_minor == 2   ? kHeaderSize12
                                      : h.version_minor == 3 ? kHeaderSize13
                                                             : kHeaderSize14;
  if (header_size < min_header_size) {
    return Invalid(absl::StrCat("header size ", header_size, " is below ", min_header_size,
                                " for version 1.", h.version_minor));
  }
  if (header_size > size) return Invalid("truncated header");

  h.offset_to_points = ReadLe<std::uint32_t>(data, kOffsetToPointsAt);
  if (h.offset_to_points < header_size) {
    return Invalid(
        absl::StrCat("offset to point data ", h.offset_to_points, " lies inside the header"));
  }
  if (h.offset_to_points > size) return Invalid("truncated before the point data");

  const std::uint8_t format_byte = data[kPointFormatAt];
  if ((format_byte & kCompressionBits) != 0) {
    return absl::InvalidArgumentError("compressed LAZ is not supported");
  }
  h.point_format = format_byte;
  if (h.point_format >= static_cast<int>(kMinRecordLength.size())) {
    return Invalid(absl::StrCat("unsupported point data format ", h.point_format));
  }
  h.point_record_length = ReadLe<std::uint16_t>(data, kRecordLengthAt);
  if (h.point_record_length < kMinRecordLength[h.point_format]) {
    return Invalid(absl::StrCat("record length ", h.point_record_length, " is below ",
                                kMinRecordLength[h.point_format], " for point format ",
                                h.point_format));
  }

  h.point_count = ReadLe<std::uint32_t>(data, kLegacyCountAt);
  // Formats 6-10 (and any file over 2^32 points) leave the legacy count at zero in 1.4.
  if (h.point_count == 0 && h.version_minor >= 4) {
    h.point_count = ReadLe<std::uint64_t>(data, kCount64At);
  }

  h.scale = ReadVector3d(data, kScaleAt);
  h.offset = ReadVector3d(data, kOffsetAt);
  for (int axis = 0; axis < 3; ++axis) {
    h.max[axis] = ReadLe<double>(data, kMaxMinAt + 16 * axis);
    h.min[axis] = ReadLe<double>(data, kMaxMinAt + 16 * axis + 8);
  }
  if (!h.scale.allFinite() || !h.offset.allFinite() || (h.scale.array() == 0.0).any()) {
    return Invalid("non-finite or zero scale/offset");
  }

  // Division instead of multiplication: a forged count must not overflow the size check.
  const std::size_t available = (size - h.offset_to_points) / h.point_record_length;
  if (h.point_count > available) {
    return Invalid(absl::StrCat("truncated point data: header declares ", h.point_count,
                                " points, file holds ", available));
  }
  return h;
}

}  // namespace

absl::StatusOr<LasPoints> ParseLas(const std::uint8_t* data, std::size_t size) {
  if (data == nullptr && size != 0) return absl::InvalidArgumentError("LAS: null buffer");
  absl::StatusOr<LasHeader> header = ParseHeader(data, size);
  if (!header.ok()) return header.status();

  LasPoints out;
  out.header = *header;
  const LasHeader& h = out.header;
  const auto n = static_cast<std::size_t>(h.point_count);
  out.xyz.reserve(n);
  out.classification.reserve(n);
  out.intensity.reserve(n);

  // Formats 6-10 moved classification to its own byte after a two-byte flags field.
  const bool extended = h.point_format >= 6;
  const std::size_t class_at = extended ? 16 : 15;
  const std::uint8_t class_mask = extended ? 0xFF : 0x1F;
  const auto stride = static_cast<std::size_t>(h.point_record_length);

  for (std::size_t i = 0; i < n; ++i) {
    const std::uint8_t* rec = data + h.offset_to_points + i * stride;
    const Eigen::Vector3d raw(static_cast<double>(ReadLe<std::int32_t>(rec, 0)),
                              static_cast<double>(ReadLe<std::int32_t>(rec, 4)),
                              static_cast<double>(ReadLe<std::int32_t>(rec, 8)));
    out.xyz.emplace_back(raw.cwiseProduct(h.scale) + h.offset);
    out.intensity.push_back(ReadLe<std::uint16_t>(rec, 12));
    out.classification.push_back(rec[class_at] & class_mask);
  }
  return out;
}

absl::StatusOr<LasPoints> ReadLas(const std::string& path) {
  struct FileCloser {
    void operator()(std::FILE* f) const { std::fclose(f); }
  };
  std::unique_ptr<std::FILE, FileCloser> file(std::fopen(path.c_str(), "rb"));
  if (!file) {
    const int error = errno;
    if (error == ENOENT) return absl::NotFoundError(absl::StrCat("no such file: ", path));
    return absl::ErrnoToStatus(error, absl::StrCat("cannot open ", path));
  }
  std::vector<std::uint8_t> bytes;
  std::array<std::uint8_t, 1 << 16> chunk;
  // Reading in chunks rather than by file size also works for pipes and reports EISDIR.
  while (true) {
    const std::size_t got = std::fread(chunk.data(), 1, chunk.size(), file.get());
    bytes.insert(bytes.end(), chunk.begin(), chunk.begin() + static_cast<std::ptrdiff_t>(got));
    if (got < chunk.size()) break;
  }
  if (std::ferror(file.get())) {
    return absl::InvalidArgumentError(absl::StrCat("cannot read ", path));
  }
  absl::StatusOr<LasPoints> points = ParseLas(bytes.data(), bytes.size());
  if (!points.ok()) {
    return absl::Status(points.status().code(),
                        absl::StrCat(points.status().message(), " (", path, ")"));
  }
  return points;
}

}  // namespace mapalign
