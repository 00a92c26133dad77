// Sub-commands of the mapalign tool that live in their own files.
#pragma once

namespace mapalign::tools {

/// `mapalign simulate ...`: returns the process exit code.
int SimulateCommand(int argc, char** argv);

/// `mapalign submap ...`: a run's first scans accumulated in the odometry frame; the exit code.
int SubmapCommand(int argc, char** argv);

/// `mapalign eval ...`: returns the process exit code.
int EvalCommand(int argc, char** argv);

}  // namespace mapalign::tools
