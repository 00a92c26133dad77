// Sub-commands of the mapalign tool that live in their own files: each one's options (for the
// command line, tools/common/cli.h) and its body.
#pragma once

#include "tools/common/args.h"
#include "tools/common/cli.h"

namespace mapalign::tools {

/// `mapalign simulate`'s options and help.
CommandSpec SimulateSpec();
/// `mapalign simulate ...`: returns the process exit code.
int SimulateCommand(const Args& a);

/// `mapalign submap`'s options and help.
CommandSpec SubmapSpec();
/// `mapalign submap ...`: a run's first scans accumulated in the odometry frame; the exit code.
int SubmapCommand(const Args& a);

/// `mapalign eval`'s options and help.
CommandSpec EvalSpec();
/// `mapalign eval ...`: returns the process exit code.
int EvalCommand(const Args& a);

}  // namespace mapalign::tools
