#include "tools/common/run_manifest.h"

#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>

#include "absl/strings/str_cat.h"
#include "core/util/file.h"
#include "tools/common/result_json.h"

namespace mapalign::tools {

nlohmann::json ManifestToJson(const RunManifest& m) {
  nlohmann::json j;
  j["format"] = kRunFormat;
  j["version"] = kRunVersion;
  j["scene"] = m.scene;
  j["seed"] = m.seed;
  j["map"] = m.map;
  j["map_offset"] = {m.map_offset.x(), m.map_offset.y(), m.map_offset.z()};
  j["scan_spacing"] = m.scan_spacing;
  j["T_map_odom"] = MatrixToJson(m.T_map_odom);
  nlohmann::json scans = nlohmann::json::array();
  for (const auto& s : m.scans) {
    scans.push_back({{"file", s.file},
                     {"T_odom_scan", MatrixToJson(s.T_odom_scan)},
                     {"T_map_scan", MatrixToJson(s.T_map_scan)}});
  }
  j["scans"] = scans;
  for (const auto& [k, v] : m.extra.items()) j[k] = v;
  return j;
}

absl::Status WriteManifest(const std::string& path, const RunManifest& m) {
  return WriteFileAtomically(path, ManifestToJson(m).dump(1) + "\n");
}

absl::StatusOr<Eigen::Isometry3d> IsometryFromJson(const nlohmann::json& j,
                                                   const std::string& what) {
  if (!j.is_array() || j.size() != 16) {
    return absl::InvalidArgumentError(absl::StrCat(what, ": expected 16 numbers"));
  }
  Eigen::Matrix4d M;
  for (int i = 0; i < 16; ++i) {
    if (!j[i].is_number() || !std::isfinite(j[i].get<double>())) {
      return absl::InvalidArgumentError(absl::StrCat(what, ": not a finite number"));
    }
    M(i / 4, i % 4) = j[i].get<double>();
  }
  const Eigen::Matrix3d R = M.topLeftCorner<3, 3>();
  if ((R.transpose() * R - Eigen::Matrix3d::Identity()).norm() > 1e-4 || R.determinant() < 0 ||
      (M.row(3) - Eigen::RowVector4d(0, 0, 0, 1)).norm() > 1e-9) {
    return absl::InvalidArgumentError(absl::StrCat(what, ": not a rigid transform"));
  }
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = R;
  T.translation() = M.topRightCorner<3, 1>();
  return T;
}

absl::StatusOr<RunManifest> ReadManifest(const std::string& path) {
  std::ifstream in(path);
  if (!in) return absl::NotFoundError(absl::StrCat("cannot open manifest ", path));
  nlohmann::json j = nlohmann::json::parse(in, nullptr, /*allow_exceptions=*/false);
  if (j.is_discarded() || !j.is_object()) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": not a JSON object"));
  }
  if (j.value("format", "") != kRunFormat || !j.contains("version") ||
      !j["version"].is_number_integer() || j["version"].get<int>() != kRunVersion) {
    return absl::InvalidArgumentError(
        absl::StrCat(path, ": not a ", kRunFormat, " manifest of version ", kRunVersion));
  }
  RunManifest m;
  if (!j.contains("map") || !j["map"].is_string() || !j.contains("scans") ||
      !j["scans"].is_array() || !j.contains("T_map_odom")) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": needs map, scans and T_map_odom"));
  }
  m.map = j["map"].get<std::string>();
  if (j.contains("scene") && j["scene"].is_string()) m.scene = j["scene"].get<std::string>();
  if (j.contains("seed") && j["seed"].is_number_unsigned()) m.seed = j["seed"].get<std::uint64_t>();
  if (j.contains("scan_spacing") && j["scan_spacing"].is_number()) {
    m.scan_spacing = j["scan_spacing"].get<double>();
  }
  if (j.contains("map_offset") && j["map_offset"].is_array() && j["map_offset"].size() == 3) {
    for (int i = 0; i < 3; ++i) {
      if (!j["map_offset"][i].is_number()) return absl::InvalidArgumentError("map_offset: numbers");
      m.map_offset[i] = j["map_offset"][i].get<double>();
    }
  }
  auto T = IsometryFromJson(j["T_map_odom"], "T_map_odom");
  if (!T.ok()) return T.status();
  m.T_map_odom = *T;
  for (std::size_t i = 0; i < j["scans"].size(); ++i) {
    const auto& s = j["scans"][i];
    const std::string what = absl::StrCat("scans[", i, "]");
    if (!s.is_object() || !s.contains("file") || !s["file"].is_string() ||
        !s.contains("T_odom_scan")) {
      return absl::InvalidArgumentError(absl::StrCat(what, ": needs file and T_odom_scan"));
    }
    ManifestScan scan;
    scan.file = s["file"].get<std::string>();
    auto To = IsometryFromJson(s["T_odom_scan"], what + ".T_odom_scan");
    if (!To.ok()) return To.status();
    scan.T_odom_scan = *To;
    if (s.contains("T_map_scan")) {
      auto Tm = IsometryFromJson(s["T_map_scan"], what + ".T_map_scan");
      if (!Tm.ok()) return Tm.status();
      scan.T_map_scan = *Tm;
    } else {
      scan.T_map_scan = m.T_map_odom * scan.T_odom_scan;
    }
    m.scans.push_back(scan);
  }
  if (m.scans.empty()) return absl::InvalidArgumentError(absl::StrCat(path, ": no scans"));
  return m;
}

int ReportFailure(const absl::Status& s) {
  std::cerr << "mapalign: " << s.message() << "\n";
  switch (s.code()) {
    case absl::StatusCode::kInvalidArgument:
    case absl::StatusCode::kNotFound:
    case absl::StatusCode::kFailedPrecondition:
    case absl::StatusCode::kDataLoss:
    case absl::StatusCode::kPermissionDenied:
    case absl::StatusCode::kOutOfRange:
      return 2;
    default:
      return 1;
  }
}

}  // namespace mapalign::tools
