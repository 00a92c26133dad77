// Command lines on CLI11. The conventions every binary's parser follows (ApplyCliConventions,
// ParseWithCli), and the sub-command tools (mapalign, mapalign-client) declared as data: every
// command's options with their help, its example, --help and --version.
#pragma once

#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "tools/common/args.h"

namespace CLI {
class App;
}  // namespace CLI

namespace mapalign::tools {

/// What a command line asks for when it parses.
enum class CliRequest { kRun, kHelp, kVersion };

/// The conventions of every binary's parser, applied before its declarations: -h/--help; an option
/// given twice counts once, the last (a repeatable one sets its own policy); help columns 30 wide;
/// unknown arguments left for ParseWithCli to name.
void ApplyCliConventions(CLI::App* app);

/// Parses argv[1..] with `app` (ApplyCliConventions, then its options). An empty `--key=` is the
/// empty value of --key (CLI11 alone would take the next argument as it). kHelp when -h/--help was
/// given, whatever else is wrong with the line. kVersion when a flag
/// whose callback throws CLI::CallForVersion was given (set_version_flag). Errors:
/// INVALID_ARGUMENT for a bad value (CLI11's message) or the first unknown flag ("unknown flag
/// --x") or stray argument ("unexpected argument 'x'"); INTERNAL for anything else thrown.
absl::StatusOr<CliRequest> ParseWithCli(CLI::App* app, int argc, const char* const* argv);

/// One option: `--name VALUE`, or `--name` alone when `value` is empty.
struct OptionSpec {
  std::string name;   ///< without the leading "--"
  std::string value;  ///< placeholder of the value in the help ("M", "FILE"); empty: a flag
  std::string help;   ///< what it does (lines after the first are indented by the help)
};

/// One command of a tool.
struct CommandSpec {
  std::string name;
  std::string summary;  ///< one line: the command's entry in the tool's list of commands
  std::string details;  ///< more on what it does, printed by `COMMAND --help`; may be empty
  std::string example;  ///< one command line, printed by `COMMAND --help`
  std::vector<OptionSpec> options;
};

/// A tool: its commands and the text around them.
struct ToolSpec {
  std::string program;      ///< "mapalign"
  std::string description;  ///< first line of --help
  /// Options every command takes, before or after the command (connection flags).
  std::vector<OptionSpec> common;
  std::string footer;  ///< end of every help text (files, exit codes)
  std::vector<CommandSpec> commands;
};

/// What a command line asks for: either text to print (help, version) or a command to run.
struct CommandLine {
  std::string output;   ///< --help / --version text for stdout (exit 0); empty: run `command`
  std::string command;  ///< the command to run
  Args args;            ///< the command's options as given
  Args common;          ///< the tool's common options as given
};

/// Parses argv[1..] (`--key value`, `--key=value`, `--flag`; an option given twice: the last one
/// counts). `--help` / `-h` anywhere, or the command `help`, gives the help of the command named
/// (the tool's when none); `--version` gives `version_line`. Errors: INVALID_ARGUMENT for no or an
/// unknown command, an unknown option, a missing value or a positional argument.
absl::StatusOr<CommandLine> ParseCommandLine(const ToolSpec& tool, const std::string& version_line,
                                             int argc, const char* const* argv);

/// The help of `command` (its summary, usage, options, details, example and the footer), or the
/// tool's (its commands and common options) when `command` is empty or unknown.
std::string HelpText(const ToolSpec& tool, absl::string_view command = "");

}  // namespace mapalign::tools
