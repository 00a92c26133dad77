// Shared by the PCD and PLY fuzz targets: the readers take a path, so each input is written to a
// per-process temporary file and read back with LoadCloud.
#pragma once

#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <string>

#include "core/cloud/io.h"

namespace mapalign::fuzz {

/// Writes `data` to a temporary file with extension `ext` and loads it; any status is fine.
inline void LoadBytesAs(const std::uint8_t* data, std::size_t size, const char* ext) {
  static const std::string path =
      "/tmp/mapalign_fuzz_" + std::to_string(::getpid()) + std::string(ext);
  std::FILE* f = std::fopen(path.c_str(), "wb");
  if (f == nullptr) return;
  if (size > 0) std::fwrite(data, 1, size, f);
  std::fclose(f);
  auto cloud = LoadCloud(path);
  if (cloud.ok()) {
    float sum = 0;
    for (const auto& p : *cloud->cloud) sum += p.x + p.y + p.z;
    (void)sum;
  }
}

}  // namespace mapalign::fuzz
