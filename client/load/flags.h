// mapalign-load's flags: what one run does (RunOptions), its hard caps, and their parsing.
#pragma once

#include <Eigen/Geometry>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "client/robot_client.h"
#include "tools/common/cli.h"

namespace mapalign::load {

// Hard caps: a load run on this workplace must stop by itself.
inline constexpr long long kMaxRequests = 100000;
inline constexpr double kMaxDurationS = 600.0;
inline constexpr long long kMaxConcurrency = 256;
inline constexpr double kMaxRunTimeS = 900.0;  ///< whole run, including draining in-flight calls
inline constexpr std::size_t kMaxPoints = 2000000;
/// A Localize scan travels in one message; stay well under the server's default 4 MiB limit.
inline constexpr std::size_t kMaxScanBytes = 3 << 20;

/// The --help text (every flag, an example, the exit codes).
std::string HelpText();

enum class Method { kAlign = 0, kLocalize = 1 };
/// "align" or "localize".
inline const char* MethodName(Method m) { return m == Method::kAlign ? "align" : "localize"; }

/// What one run does (the flags, with their defaults).
struct RunOptions {
  std::string server = "127.0.0.1:50051";
  bool allow_remote = false;
  std::string map_id;
  int concurrency = 4;
  long long requests = 0;  // 0: bounded by duration only (still capped)
  double duration_s = 0.0;
  double max_time_s = 0.0;
  double timeout_s = 60.0;
  std::string submap;
  std::vector<std::size_t> points;
  double localize_share = 0.0;
  int localize_scans = 2;
  std::string preset;
  double voxel_size = 0.0;
  std::string grid_mode;  ///< "", "auto", "only" or "off" ("": the preset's)
  std::optional<Eigen::Isometry3d> truth;
  double tol_translation = 1.0;
  double tol_rotation_deg = 5.0;
  double wait_ready_s = 0.0;
  std::uint64_t seed = 1;
  std::string json_path;
  bool quiet = false;
  client::RobotClientOptions connection;  // TLS files and token
};

/// True when `target` (HOST:PORT, [V6]:PORT, optional ipv4:/ipv6:/dns:/// scheme, or unix:PATH)
/// names this machine's loopback.
bool IsLoopbackTarget(std::string target);

/// The run the command line asks for; `request` says whether it asks for the help or the version
/// instead (the options are then not checked). Errors: INVALID_ARGUMENT for an unknown flag, a bad
/// value, a value over a cap, or a remote --server without --allow-remote.
absl::StatusOr<RunOptions> ParseFlags(int argc, char** argv, tools::CliRequest* request);

}  // namespace mapalign::load
