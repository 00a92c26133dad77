// A small reader for uncompressed LAS 1.2-1.4 files (point data formats 0-10).
// No Debian package reads LAS (no PDAL, libLAS or LASzip), hence this reader.
#pragma once

#include <Eigen/Core>
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "absl/status/statusor.h"

namespace mapalign {

/// Header fields of a LAS file that the reader uses.
struct LasHeader {
  int version_major = 0;
  int version_minor = 0;
  int point_format = 0;           ///< 0-10
  int point_record_length = 0;    ///< bytes per point record
  std::uint64_t point_count = 0;  ///< from the legacy or the 1.4 64-bit count
  std::uint32_t offset_to_points = 0;
  Eigen::Vector3d scale = Eigen::Vector3d::Ones();
  Eigen::Vector3d offset = Eigen::Vector3d::Zero();
  Eigen::Vector3d min = Eigen::Vector3d::Zero();
  Eigen::Vector3d max = Eigen::Vector3d::Zero();
};

/// Points of a LAS file in the file's own unit, in double precision.
struct LasPoints {
  LasHeader header;
  std::vector<Eigen::Vector3d> xyz;          ///< X*scale+offset, in the file's unit
  std::vector<std::uint8_t> classification;  ///< ASPRS class per point (ground = 2)
  std::vector<std::uint16_t> intensity;
};

/// Parses a LAS file held in memory. Errors: INVALID_ARGUMENT for a bad signature, an unsupported
/// version or point format, compressed (LAZ) data, or a truncated file.
absl::StatusOr<LasPoints> ParseLas(const std::uint8_t* data, std::size_t size);

/// Reads and parses a LAS file. Errors: NOT_FOUND when missing, otherwise as ParseLas.
absl::StatusOr<LasPoints> ReadLas(const std::string& path);

}  // namespace mapalign
