#include "core/cloud/io.h"

#include <pcl/PCLPointCloud2.h>
#include <pcl/io/pcd_io.h>
#include <pcl/io/ply_io.h>

#include <algorithm>
#include <array>
#include <cctype>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <exception>
#include <filesystem>
#include <fstream>
#include <limits>
#include <new>
#include <sstream>
#include <system_error>
#include <utility>
#include <vector>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/string_view.h"
#include "core/cloud/las_reader.h"

namespace mapalign {
namespace {

constexpr double kFootInMetres = 0.3048;

std::string LowerExtension(const std::string& path) {
  std::string ext = std::filesystem::path(path).extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return ext;
}

bool IsFinite(const PointT& p) {
  return std::isfinite(p.x) && std::isfinite(p.y) && std::isfinite(p.z);
}

// Reads one scalar of any PCL field type as float; PLY files written by CloudCompare and others
// store double or integer vertices, which pcl::fromPCLPointCloud2 would silently zero for XYZ.
float ReadField(const std::uint8_t* at, std::uint8_t datatype) {
  auto read = [at](auto tag) {
    decltype(tag) v;
    std::memcpy(&v, at, sizeof(v));
    return static_cast<float>(v);
  };
  switch (datatype) {
    case pcl::PCLPointField::INT8:
      return read(std::int8_t{});
    case pcl::PCLPointField::UINT8:
      return read(std::uint8_t{});
    case pcl::PCLPointField::INT16:
      return read(std::int16_t{});
    case pcl::PCLPointField::UINT16:
      return read(std::uint16_t{});
    case pcl::PCLPointField::INT32:
      return read(std::int32_t{});
    case pcl::PCLPointField::UINT32:
      return read(std::uint32_t{});
    case pcl::PCLPointField::FLOAT32:
      return read(float{});
    case pcl::PCLPointField::FLOAT64:
      return read(double{});
    default:
      return std::numeric_limits<float>::quiet_NaN();
  }
}

std::size_t FieldSize(std::uint8_t datatype) {
  switch (datatype) {
    case pcl::PCLPointField::INT8:
    case pcl::PCLPointField::UINT8:
      return 1;
    case pcl::PCLPointField::INT16:
    case pcl::PCLPointField::UINT16:
      return 2;
    case pcl::PCLPointField::INT32:
    case pcl::PCLPointField::UINT32:
    case pcl::PCLPointField::FLOAT32:
      return 4;
    case pcl::PCLPointField::FLOAT64:
      return 8;
    default:
      return 0;
  }
}

// Extracts x/y/z from a loaded blob, checking every offset against the blob so that a header that
// disagrees with its data cannot make us read out of bounds.
absl::StatusOr<CloudPtr> XyzFromBlob(const pcl::PCLPointCloud2& blob, const std::string& path) {
  std::array<const pcl::PCLPointField*, 3> fields = {nullptr, nullptr, nullptr};
  constexpr std::array<const char*, 3> kNames = {"x", "y", "z"};
  for (const pcl::PCLPointField& f : blob.fields) {
    for (int axis = 0; axis < 3; ++axis) {
      if (f.name == kNames[axis] && fields[axis] == nullptr) fields[axis] = &f;
    }
  }
  for (int axis = 0; axis < 3; ++axis) {
    const pcl::PCLPointField* f = fields[axis];
    if (f == nullptr) {
      return absl::InvalidArgumentError(absl::StrCat("no '", kNames[axis], "' field in ", path));
    }
    const std::size_t size = FieldSize(f->datatype);
    if (size == 0 || std::size_t{f->offset} + size > blob.point_step) {
      return absl::InvalidArgumentError(
          absl::StrCat("unsupported or malformed '", kNames[axis], "' field in ", path));
    }
  }
  const std::size_t width = blob.width;
  const std::size_t height = blob.height;
  if (width != 0 && height != 0 &&
      (std::size_t{blob.row_step} < width * blob.point_step ||
       blob.data.size() / blob.row_step < height)) {
    return absl::InvalidArgumentError(absl::StrCat("point data shorter than declared in ", path));
  }
  auto cloud = std::make_shared<Cloud>();
  cloud->reserve(width * height);
  for (std::size_t row = 0; row < height; ++row) {
    for (std::size_t col = 0; col < width; ++col) {
      const std::uint8_t* point = blob.data.data() + row * blob.row_step + col * blob.point_step;
      cloud->push_back(PointT(ReadField(point + fields[0]->offset, fields[0]->datatype),
                              ReadField(point + fields[1]->offset, fields[1]->datatype),
                              ReadField(point + fields[2]->offset, fields[2]->datatype)));
    }
  }
  return cloud;
}

// Parses a whole token as an unsigned integer that fits in 32 bits (PCD counts are uint32).
bool ParseCount(const std::string& token, std::uint64_t* value) {
  if (token.empty() || token.size() > 10) return false;
  std::uint64_t v = 0;
  for (char c : token) {
    if (c < '0' || c > '9') return false;
    v = v * 10 + static_cast<std::uint64_t>(c - '0');
  }
  if (v > std::numeric_limits<std::uint32_t>::max()) return false;
  *value = v;
  return true;
}

// The InvalidArgument error of the malformed PCD header of `path`, saying `why`.
absl::Status MalformedPcd(const std::string& path, absl::string_view why) {
  return absl::InvalidArgumentError(absl::StrCat("malformed PCD header (", why, "): ", path));
}

// What a PCD header declares, as far as CheckPcdHeader needs it.
// Bytes of one PCD point at most (PCL's point_step): generous for descriptor clouds (SHOT: 352
// floats), and small enough that the bound below cannot overflow.
constexpr std::uint64_t kMaxPcdPointBytes = 1 << 20;

struct PcdHeader {
  std::vector<std::string> fields, sizes, types, counts;
  std::uint64_t width = 0, height = 1, points = 0;
  bool has_width = false, has_points = false, has_data = false;
  std::string data;  ///< ascii, binary or binary_compressed
};

// Takes the header line `key values...` into *header. Errors: a malformed value or an unknown key.
absl::Status ParsePcdLine(const std::string& key, const std::vector<std::string>& values,
                          const std::string& path, PcdHeader* header) {
  if (key == "FIELDS" || key == "COLUMNS") {
    header->fields = values;
  } else if (key == "SIZE") {
    header->sizes = values;
  } else if (key == "TYPE") {
    header->types = values;
  } else if (key == "COUNT") {
    header->counts = values;
  } else if (key == "WIDTH" || key == "HEIGHT" || key == "POINTS") {
    std::uint64_t v = 0;
    if (values.size() != 1 || !ParseCount(values[0], &v)) return MalformedPcd(path, key);
    if (key == "WIDTH") {
      header->width = v;
      header->has_width = true;
    } else if (key == "HEIGHT") {
      header->height = v;
    } else {
      header->points = v;
      header->has_points = true;
    }
  } else if (key == "DATA") {
    if (values.size() != 1 ||
        (values[0] != "ascii" && values[0] != "binary" && values[0] != "binary_compressed")) {
      return MalformedPcd(path, "DATA");
    }
    header->data = values[0];
    header->has_data = true;
  } else if (key != "VERSION" && key != "VIEWPOINT") {
    // Cut: the "key" of a garbage file can be megabytes long, and it ends up in logs.
    return MalformedPcd(
        path, absl::StrCat("unknown line '", key.substr(0, 32), key.size() > 32 ? "...'" : "'"));
  }
  return absl::OkStatus();
}

// Reads header lines from *lines into *header up to and including DATA (or the end of *lines).
absl::Status ParsePcdHeader(std::istringstream* lines, const std::string& path, PcdHeader* header) {
  std::string line;
  while (!header->has_data && std::getline(*lines, line)) {
    std::istringstream words(line);
    std::string key;
    if (!(words >> key)) {
      // PCL skips an empty line but ends its header at a blank one (spaces or tabs only), and then
      // dereferences the first of no fields (found by tests/fuzz/fuzz_pcd).
      if (line.empty()) continue;
      return MalformedPcd(path, "blank line in the header");
    }
    if (key[0] == '#') continue;
    std::vector<std::string> values;
    for (std::string w; words >> w;) values.push_back(w);
    if (absl::Status s = ParsePcdLine(key, values, path, header); !s.ok()) return s;
  }
  return absl::OkStatus();
}

// Checks that the header's fields agree in number with their sizes, types and counts, that each
// field's type is one PCL reads, that WIDTH, DATA and POINTS are consistent, and that the points
// it promises fit in a file of file_bytes.
absl::Status CheckPcdFields(const PcdHeader& header, std::uint64_t file_bytes,
                            const std::string& path) {
  const std::vector<std::string>& fields = header.fields;
  if (fields.empty()) return MalformedPcd(path, "no FIELDS");
  if (header.sizes.size() != fields.size() || header.types.size() != fields.size()) {
    return MalformedPcd(path, "SIZE/TYPE");
  }
  if (!header.counts.empty() && header.counts.size() != fields.size()) {
    return MalformedPcd(path, "COUNT");
  }
  std::uint64_t point_bytes = 0;  // PCL's point_step
  for (std::size_t i = 0; i < fields.size(); ++i) {
    const std::string& t = header.types[i];
    const std::string& z = header.sizes[i];
    const bool size_ok = z == "1" || z == "2" || z == "4" || z == "8";
    if (!size_ok || (t != "I" && t != "U" && t != "F") || (t == "F" && z != "4" && z != "8")) {
      return MalformedPcd(path, absl::StrCat("type of field '", fields[i], "'"));
    }
    std::uint64_t count = 1;
    if (!header.counts.empty() && (!ParseCount(header.counts[i], &count) || count == 0)) {
      return MalformedPcd(path, "COUNT");
    }
    point_bytes += count * static_cast<std::uint64_t>(z[0] - '0');
    if (point_bytes > kMaxPcdPointBytes) return MalformedPcd(path, "COUNT");
  }
  if (!header.has_width || !header.has_data) return MalformedPcd(path, "no WIDTH or DATA");
  if (header.has_points && header.points != header.width * header.height) {
    return MalformedPcd(path, "POINTS != WIDTH * HEIGHT");
  }
  // PCL allocates the whole cloud from the header before it reads any point, so a header that
  // promises more than the file can hold would allocate gigabytes. Binary points are stored as
  // they are; an ascii value takes at least 2 characters for at most 8 bytes; LZF expands at
  // most about 100-fold.
  const std::uint64_t bound = header.data == "binary"  ? file_bytes
                              : header.data == "ascii" ? 4 * file_bytes
                                                       : 128 * file_bytes;
  if (header.height > 0 && header.width > UINT64_MAX / header.height) {
    return MalformedPcd(path, "WIDTH * HEIGHT");
  }
  const std::uint64_t points = header.width * header.height;
  if (points > 0 && point_bytes > bound / points) {
    return MalformedPcd(path, "more points than the file holds");
  }
  return absl::OkStatus();
}

// PCL's header loop does not stop at DATA: it goes on reading lines, skipping empty and '#'
// ones, until one does not start with a header keyword, so binary data that begins with, say,
// "COLUMNS" redefines the fields and PCL then reads out of bounds (found by tests/fuzz/fuzz_pcd).
// Checks that the first such line after DATA in *lines starts with no keyword.
absl::Status CheckPcdDataStart(std::istringstream* lines, const std::string& path) {
  static constexpr std::array<const char*, 11> kKeywords = {
      "FIELDS", "COLUMNS",   "SIZE",   "TYPE", "COUNT",  "WIDTH",
      "HEIGHT", "VIEWPOINT", "POINTS", "DATA", "VERSION"};
  std::string line;
  while (std::getline(*lines, line)) {
    const std::size_t start = line.find_first_not_of("\t\r ");
    if (start == std::string::npos || line[start] == '#') continue;
    const std::string first = line.substr(start, line.find_first_of("\t\r ", start) - start);
    for (const char* k : kKeywords) {
      if (first.rfind(k, 0) == 0)
        return MalformedPcd(path, "data that PCL would read as a header line");
    }
    break;
  }
  return absl::OkStatus();
}

// PCL 1.13's PCD reader crashes on some malformed headers (e.g. one declaring no field: it then
// dereferences fields[0], fixed upstream in PCL PR #5855), so the header is checked here against
// the PCD v0.7 format before PCL sees the file.
absl::Status CheckPcdHeader(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::InvalidArgumentError(absl::StrCat("cannot open ", path));
  // Only the start is read: the header precedes DATA, and binary data must not be scanned whole.
  std::string head(64 * 1024, '\0');
  in.read(head.data(), static_cast<std::streamsize>(head.size()));
  head.resize(static_cast<std::size_t>(in.gcount()));
  std::istringstream lines(head);
  PcdHeader header;
  if (absl::Status s = ParsePcdHeader(&lines, path, &header); !s.ok()) return s;
  std::error_code ec;
  const std::uint64_t file_bytes = std::filesystem::file_size(path, ec);
  if (ec) return absl::InvalidArgumentError(absl::StrCat("cannot stat ", path, ": ", ec.message()));
  if (absl::Status s = CheckPcdFields(header, file_bytes, path); !s.ok()) return s;
  return CheckPcdDataStart(&lines, path);
}

bool IsPlyScalarType(const std::string& t) {
  static const std::array<const char*, 16> kTypes = {
      "char", "uchar", "short", "ushort", "int",   "uint",   "float",   "double",
      "int8", "uint8", "int16", "uint16", "int32", "uint32", "float32", "float64"};
  return std::find(kTypes.begin(), kTypes.end(), t) != kTypes.end();
}

// PCL 1.13's PLY reader aborts (assert, also in Debian's release build) or misreads on some
// malformed headers, e.g. a list property inside the vertex element (found by tests/fuzz/fuzz_ply),
// so the header is checked here against the PLY format first. Only a file whose header is well
// formed, whose vertex element has scalar properties only, and whose counts are sane reaches PCL.
absl::Status CheckPlyHeader(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::InvalidArgumentError(absl::StrCat("cannot open ", path));
  std::string head(64 * 1024, '\0');
  in.read(head.data(), static_cast<std::streamsize>(head.size()));
  head.resize(static_cast<std::size_t>(in.gcount()));
  auto bad = [&path](absl::string_view why) {
    return absl::InvalidArgumentError(absl::StrCat("malformed PLY header (", why, "): ", path));
  };
  std::istringstream lines(head);
  std::string line;
  if (!std::getline(lines, line) || (line != "ply" && line != "ply\r")) return bad("no 'ply'");
  std::string element;
  bool has_format = false, has_end = false, has_vertex = false;
  std::array<bool, 3> xyz = {false, false, false};
  while (!has_end && std::getline(lines, line)) {
    if (!line.empty() && line.back() == '\r') line.pop_back();
    std::istringstream words(line);
    std::string key;
    if (!(words >> key)) return bad("empty line");
    std::vector<std::string> v;
    for (std::string w; words >> w;) v.push_back(w);
    if (key == "comment" || key == "obj_info") continue;
    if (key == "format") {
      if (has_format || v.size() != 2 || v[1] != "1.0" ||
          (v[0] != "ascii" && v[0] != "binary_little_endian" && v[0] != "binary_big_endian")) {
        return bad("format");
      }
      has_format = true;
    } else if (key == "element") {
      std::uint64_t count = 0;
      // PCL keeps element counts in int.
      if (!has_format || v.size() != 2 || !ParseCount(v[1], &count) ||
          count > static_cast<std::uint64_t>(std::numeric_limits<int>::max())) {
        return bad("element");
      }
      element = v[0];
      if (element == "vertex") {
        if (has_vertex) return bad("two vertex elements");
        has_vertex = true;
      }
    } else if (key == "property") {
      if (element.empty()) return bad("property before any element");
      const bool list = !v.empty() && v[0] == "list";
      if (list) {
        // A list in the vertex element (or in PCL's camera element) is what PCL asserts on; we
        // only read x, y, z scalars anyway.
        if (element == "vertex" || element == "camera") {
          return bad(absl::StrCat("list property in element '", element.substr(0, 32), "'"));
        }
        if (v.size() != 4 || !IsPlyScalarType(v[1]) || !IsPlyScalarType(v[2])) {
          return bad("list property");
        }
      } else {
        if (v.size() != 2 || !IsPlyScalarType(v[0])) return bad("property");
        if (element == "vertex") {
          for (int axis = 0; axis < 3; ++axis) {
            if (v[1] == std::string(1, static_cast<char>('x' + axis))) {
              if (xyz[axis]) return bad("duplicate vertex property");
              xyz[axis] = true;
            }
          }
        }
      }
    } else if (key == "end_header") {
      has_end = true;
    } else {
      return bad(absl::StrCat("unknown line '", key.substr(0, 32), key.size() > 32 ? "...'" : "'"));
    }
  }
  if (!has_end) return bad("no end_header in the first 64 KiB");
  if (!has_vertex || !xyz[0] || !xyz[1] || !xyz[2]) return bad("no vertex x, y, z");
  return absl::OkStatus();
}

absl::StatusOr<CloudPtr> LoadPclFile(const std::string& path, bool ply) {
  if (absl::Status status = ply ? CheckPlyHeader(path) : CheckPcdHeader(path); !status.ok()) {
    return status;
  }
  pcl::PCLPointCloud2 blob;
  int result = -1;
  try {
    result = ply ? pcl::io::loadPLYFile(path, blob) : pcl::io::loadPCDFile(path, blob);
  } catch (const std::bad_alloc&) {
    return absl::ResourceExhaustedError(absl::StrCat("out of memory reading ", path));
  } catch (const std::exception& e) {
    return absl::InvalidArgumentError(absl::StrCat("cannot parse ", path, ": ", e.what()));
  } catch (...) {
    return absl::InvalidArgumentError(absl::StrCat("cannot parse ", path));
  }
  if (result < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("cannot parse ", ply ? "PLY" : "PCD", " file ", path));
  }
  return XyzFromBlob(blob, path);
}

// LAS coordinates are geo-referenced (often 1e5-1e6 m): float keeps only ~0.1 m there, so the
// bounding-box centre is subtracted in double before the conversion.
absl::StatusOr<LoadedCloud> LoadLas(const std::string& path, const LoadOptions& options) {
  absl::StatusOr<LasPoints> las = ReadLas(path);
  if (!las.ok()) return las.status();
  const double unit = options.las_units == LengthUnit::kFeet ? kFootInMetres : 1.0;

  Eigen::Vector3d lo = Eigen::Vector3d::Constant(std::numeric_limits<double>::infinity());
  Eigen::Vector3d hi = -lo;
  for (Eigen::Vector3d& p : las->xyz) {
    p *= unit;
    if (p.allFinite()) {
      lo = lo.cwiseMin(p);
      hi = hi.cwiseMax(p);
    }
  }
  LoadedCloud out;
  out.points_read = las->xyz.size();
  if (lo.allFinite()) {
    const Eigen::Vector3d centre = 0.5 * (lo + hi);
    if (centre.norm() > options.recentre_threshold) out.offset = centre.array().round().matrix();
  }
  Cloud raw;
  raw.reserve(las->xyz.size());
  for (const Eigen::Vector3d& p : las->xyz) {
    const Eigen::Vector3f q = (p - out.offset).cast<float>();
    raw.push_back(PointT(q.x(), q.y(), q.z()));
  }
  out.cloud = RemoveNonFinite(raw, &out.dropped_nonfinite);
  return out;
}

}  // namespace

absl::StatusOr<LoadedCloud> LoadCloud(const std::string& path, const LoadOptions& options) {
  std::error_code ec;
  const std::filesystem::file_status status = std::filesystem::status(path, ec);
  if (!std::filesystem::exists(status)) {
    return absl::NotFoundError(absl::StrCat("no such file: ", path));
  }
  if (!std::filesystem::is_regular_file(status)) {
    return absl::InvalidArgumentError(absl::StrCat("not a regular file: ", path));
  }
  const std::string ext = LowerExtension(path);
  if (ext != ".pcd" && ext != ".ply" && ext != ".las") {
    return absl::InvalidArgumentError(
        absl::StrCat("unknown cloud extension '", ext, "' (expected .pcd, .ply or .las): ", path));
  }
  const std::uintmax_t size = std::filesystem::file_size(path, ec);
  if (ec) return absl::InvalidArgumentError(absl::StrCat("cannot stat ", path, ": ", ec.message()));
  if (size == 0) return absl::InvalidArgumentError(absl::StrCat("empty file: ", path));

  LoadedCloud out;
  if (ext == ".las") {
    absl::StatusOr<LoadedCloud> las = LoadLas(path, options);
    if (!las.ok()) return las.status();
    out = *std::move(las);
  } else {
    absl::StatusOr<CloudPtr> cloud = LoadPclFile(path, ext == ".ply");
    if (!cloud.ok()) return cloud.status();
    out.points_read = (*cloud)->size();
    out.cloud = RemoveNonFinite(**cloud, &out.dropped_nonfinite);
  }
  if (out.cloud->empty()) {
    return absl::InvalidArgumentError(absl::StrCat("no finite points in ", path, " (",
                                                   out.points_read, " read, ",
                                                   out.dropped_nonfinite, " non-finite)"));
  }
  return out;
}

CloudPtr RemoveNonFinite(const Cloud& cloud, std::size_t* dropped) {
  auto out = std::make_shared<Cloud>();
  out->header = cloud.header;
  out->sensor_origin_ = cloud.sensor_origin_;
  out->sensor_orientation_ = cloud.sensor_orientation_;
  out->reserve(cloud.size());
  for (const PointT& p : cloud) {
    if (IsFinite(p)) out->push_back(p);
  }
  // push_back already keeps width = size and height = 1 (an organised cloud is unorganised now).
  out->is_dense = true;
  if (dropped != nullptr) *dropped = cloud.size() - out->size();
  return out;
}

absl::Status SavePcd(const std::string& path, const Cloud& cloud) {
  // PCL's writer requires width * height == size; a cloud filled by hand may not keep that.
  const Cloud* to_write = &cloud;
  Cloud flat;
  if (std::size_t{cloud.width} * cloud.height != cloud.size()) {
    flat = cloud;
    flat.width = static_cast<std::uint32_t>(flat.size());
    flat.height = 1;
    to_write = &flat;
  }
  int result = -1;
  try {
    result = pcl::io::savePCDFileBinary(path, *to_write);
  } catch (const std::exception& e) {
    return absl::InternalError(absl::StrCat("cannot write ", path, ": ", e.what()));
  } catch (...) {
    return absl::InternalError(absl::StrCat("cannot write ", path));
  }
  if (result < 0) return absl::InternalError(absl::StrCat("cannot write ", path));
  return absl::OkStatus();
}

}  // namespace mapalign
