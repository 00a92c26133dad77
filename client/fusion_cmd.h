// The fusion commands of mapalign-client: octomap, traversability, watch.
#pragma once

#include <functional>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "client/robot_client.h"
#include "tools/common/args.h"
#include "tools/common/cli.h"

namespace mapalign::client {

/// True for the commands RunFusionCommand handles.
bool IsFusionCommand(const std::string& cmd);

/// The command-line declarations of the commands RunFusionCommand handles.
std::vector<tools::CommandSpec> FusionCommandSpecs();

/// Runs `cmd` against map `id`; returns the process exit code. `fail(status, from_server)`
/// reports an error and gives its exit code (2 bad input, 3 server).
int RunFusionCommand(RobotClient& client, const std::string& cmd, const std::string& id,
                     const tools::Args& a,
                     const std::function<int(const absl::Status&, bool)>& fail);

}  // namespace mapalign::client
