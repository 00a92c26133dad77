#include "server/options.h"

#include <cmath>
#include <set>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/string_view.h"

namespace mapalign::server {
namespace {

absl::Status Bad(absl::string_view flag, absl::string_view why) {
  return absl::InvalidArgumentError(absl::StrCat("--", flag, ": ", why));
}

absl::Status ParseInt(absl::string_view flag, const std::string& v, long long lo, long long hi,
                      long long* out) {
  long long x = 0;
  if (!absl::SimpleAtoi(v, &x) || x < lo || x > hi) {
    return Bad(flag, absl::StrCat("expected an integer in [", lo, ", ", hi, "], got '", v, "'"));
  }
  *out = x;
  return absl::OkStatus();
}

absl::Status ParseDouble(absl::string_view flag, const std::string& v, double* out) {
  double x = 0;
  if (!absl::SimpleAtod(v, &x) || !std::isfinite(x) || x < 0) {
    return Bad(flag, absl::StrCat("expected a non-negative number, got '", v, "'"));
  }
  *out = x;
  return absl::OkStatus();
}

bool ValidHostPort(const std::string& s) {
  const auto colon = s.rfind(':');
  if (colon == std::string::npos || colon == 0 || colon + 1 == s.size()) return false;
  int port = 0;
  return absl::SimpleAtoi(s.substr(colon + 1), &port) && port >= 0 && port <= 65535;
}

}  // namespace

const char* ServerUsage() {
  return R"(usage: mapalign-server [options]
  --listen HOST:PORT        gRPC address (default 127.0.0.1:50051; port 0: any free port)
  --map ID=PATH             map to load at start (repeatable); health NOT_SERVING until all READY
  --cache-dir DIR           map index cache (content hash + feature parameters); default none
  --workers N               alignments running at once (default 2)
  --max-queue N             alignments waiting for a worker (default 8); more: RESOURCE_EXHAUSTED
  --metrics HOST:PORT       Prometheus /metrics exposer (default: none)
  --preset NAME             preset the maps are indexed with (default "default")
  --voxel-size M            working voxel size [m] (default: the preset's)
  --descriptor-radius M     descriptor support radius [m] (default: 5 x voxel)
  --threads N               OpenMP threads per alignment (default 0: all cores)
  --max-points N            points per sub-map (default 2000000)
  --max-map-points N        points per uploaded map (default 50000000)
  --max-bytes N             gRPC receive limit per message [bytes] (default 4194304)
  --units metres|feet       unit of LAS map files (default metres)
  --port-file PATH          write the bound port there once listening
  --shutdown-grace S        seconds in-flight RPCs get on SIGINT/SIGTERM (default 5)
  --log-level LEVEL         trace, debug, info, warn, error (default info)
)";
}

absl::StatusOr<ServerOptions> ParseServerFlags(int argc, const char* const* argv, bool* help) {
  ServerOptions o;
  *help = false;
  std::set<std::string> ids;
  for (int i = 1; i < argc; ++i) {
    std::string arg = argv[i];
    if (arg == "--help" || arg == "-h") {
      *help = true;
      return o;
    }
    if (arg.rfind("--", 0) != 0) {
      return absl::InvalidArgumentError(absl::StrCat("unexpected argument '", arg, "'"));
    }
    std::string key = arg.substr(2), value;
    if (const auto eq = key.find('='); eq != std::string::npos) {
      value = key.substr(eq + 1);
      key = key.substr(0, eq);
    } else {
      if (i + 1 >= argc) return Bad(key, "missing value");
      value = argv[++i];
    }
    long long n = 0;
    absl::Status s;
    if (key == "listen") {
      if (!ValidHostPort(value))
        return Bad(key, absl::StrCat("expected HOST:PORT, got '", value, "'"));
      o.listen = value;
    } else if (key == "map") {
      const auto eq = value.find('=');
      if (eq == std::string::npos || eq == 0 || eq + 1 == value.size()) {
        return Bad(key, absl::StrCat("expected ID=PATH, got '", value, "'"));
      }
      MapSpec m{value.substr(0, eq), value.substr(eq + 1)};
      if (!ids.insert(m.id).second) return Bad(key, absl::StrCat("duplicate map id '", m.id, "'"));
      o.maps.push_back(std::move(m));
    } else if (key == "cache-dir") {
      o.cache_dir = value;
    } else if (key == "workers") {
      s = ParseInt(key, value, 1, 256, &n);
      o.workers = static_cast<int>(n);
    } else if (key == "max-queue") {
      s = ParseInt(key, value, 0, 100000, &n);
      o.max_queue = static_cast<int>(n);
    } else if (key == "metrics") {
      if (!value.empty() && !ValidHostPort(value)) {
        return Bad(key, absl::StrCat("expected HOST:PORT, got '", value, "'"));
      }
      o.metrics = value;
    } else if (key == "preset") {
      o.preset = value;
    } else if (key == "voxel-size") {
      s = ParseDouble(key, value, &o.voxel_size);
      if (s.ok() && o.voxel_size <= 0) s = Bad(key, "must be > 0");
    } else if (key == "descriptor-radius") {
      s = ParseDouble(key, value, &o.descriptor_radius);
    } else if (key == "threads") {
      s = ParseInt(key, value, 0, 1024, &n);
      o.threads = static_cast<int>(n);
    } else if (key == "max-points") {
      s = ParseInt(key, value, 1, 1LL << 40, &n);
      o.max_points = static_cast<std::size_t>(n);
    } else if (key == "max-map-points") {
      s = ParseInt(key, value, 1, 1LL << 40, &n);
      o.max_map_points = static_cast<std::size_t>(n);
    } else if (key == "max-bytes") {
      s = ParseInt(key, value, 4096, 1LL << 30, &n);
      o.max_message_bytes = static_cast<int>(n);
    } else if (key == "units") {
      if (value == "feet" || value == "ft") {
        o.units = LengthUnit::kFeet;
      } else if (value == "metres" || value == "meters" || value == "m") {
        o.units = LengthUnit::kMetres;
      } else {
        return Bad(key, absl::StrCat("expected metres or feet, got '", value, "'"));
      }
    } else if (key == "port-file") {
      o.port_file = value;
    } else if (key == "shutdown-grace") {
      s = ParseDouble(key, value, &o.shutdown_grace_s);
    } else if (key == "log-level") {
      static const std::set<std::string> kLevels = {"trace", "debug", "info",
                                                    "warn",  "error", "off"};
      if (kLevels.count(value) == 0) return Bad(key, absl::StrCat("unknown level '", value, "'"));
      o.log_level = value;
    } else {
      return absl::InvalidArgumentError(absl::StrCat("unknown flag --", key));
    }
    if (!s.ok()) return s;
  }
  return o;
}

}  // namespace mapalign::server
