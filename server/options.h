// Options of mapalign-server, filled from flags in main and passed down (no globals).
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "core/cloud/io.h"

namespace mapalign::server {

/// A map to load at start: --map ID=PATH.
struct MapSpec {
  std::string id;
  std::string path;
};

struct ServerOptions {
  std::string listen = "127.0.0.1:50051";  ///< HOST:PORT; port 0 picks a free one
  std::vector<MapSpec> maps;               ///< loaded at start; health is NOT_SERVING until READY
  std::string cache_dir;                   ///< map index cache; empty: no cache
  int workers = 2;                         ///< alignments running at once
  int max_queue = 8;               ///< alignments waiting beyond those; more: RESOURCE_EXHAUSTED
  std::string metrics;             ///< HOST:PORT of the Prometheus exposer; empty: none
  std::string preset = "default";  ///< preset the maps are indexed with
  double voxel_size = 0.0;         ///< [m]; 0: the preset's
  double descriptor_radius = 0.0;  ///< [m]; 0: derived from the voxel size
  int threads = 0;                 ///< OpenMP threads per alignment; 0: all cores
  std::size_t max_points = 2'000'000;       ///< points per sub-map (Align)
  std::size_t max_map_points = 50'000'000;  ///< points per uploaded map (UploadMap)
  int max_message_bytes = 4 << 20;          ///< gRPC receive limit per message [bytes]
  LengthUnit units = LengthUnit::kMetres;   ///< unit of LAS map files
  std::string port_file;                    ///< written with the bound port once listening
  double shutdown_grace_s = 5.0;            ///< in-flight RPCs get this long at shutdown [s]
  std::string log_level = "info";           ///< spdlog level
};

/// Usage text of the flags.
const char* ServerUsage();

/// Parses argv[1..] (--key value or --key=value; --map repeatable). Errors: INVALID_ARGUMENT for an
/// unknown flag, a missing or malformed value, or a duplicate map id. `help` is set for --help.
absl::StatusOr<ServerOptions> ParseServerFlags(int argc, const char* const* argv, bool* help);

}  // namespace mapalign::server
