#include "tools/common/cli.h"

#include <CLI/CLI.hpp>
#include <map>
#include <memory>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"

namespace mapalign::tools {
namespace {

// Where CLI11 writes the values: command name ("" for the common options) → option → value
// ("1" for a flag given, or given =true).
using Values = std::map<std::string, std::map<std::string, std::string>>;

// Declares `options` on `app`, their values going to `values`.
void AddOptions(CLI::App* app, const std::vector<OptionSpec>& options,
                std::map<std::string, std::string>* values) {
  for (const OptionSpec& o : options) {
    const std::string flag = "--" + o.name;
    if (o.value.empty()) {
      // `--flag` or `--flag=true|false`; any other value is a parse error.
      app->add_flag_callback(
          flag, [values, name = o.name] { (*values)[name] = "1"; }, o.help);
    } else {
      app->add_option(flag, (*values)[o.name], o.help)->type_name(o.value);
    }
  }
}

// The end of a command's help: details, its example, where the common options are, the footer.
std::string CommandFooter(const ToolSpec& tool, const CommandSpec& c) {
  std::string out;
  if (!c.details.empty()) absl::StrAppend(&out, c.details, "\n\n");
  absl::StrAppend(&out, "Example:\n  ", c.example, "\n\n");
  if (!tool.common.empty()) {
    std::vector<std::string> names;
    for (const OptionSpec& o : tool.common) names.push_back("--" + o.name);
    absl::StrAppend(&out, "Options of every command, before or after it (`", tool.program,
                    " --help`):\n  ", absl::StrJoin(names, ", "), "\n\n");
  }
  absl::StrAppend(&out, tool.footer);
  return out;
}

// The whole command line of `tool` as a CLI11 application; values land in `values`.
std::unique_ptr<CLI::App> MakeApp(const ToolSpec& tool, const std::string& version_line,
                                  Values* values) {
  auto app = std::make_unique<CLI::App>(tool.description, tool.program);
  ApplyCliConventions(app.get());
  app->footer(tool.footer);
  app->set_help_flag("-h,--help", "this text; COMMAND --help: that command's own");
  app->set_version_flag("--version", version_line, "version and commit");
  AddOptions(app.get(), tool.common, &(*values)[""]);
  for (const CommandSpec& c : tool.commands) {
    CLI::App* sub = app->add_subcommand(c.name, c.summary);
    sub->group("Commands");
    sub->fallthrough();  // the common options may follow the command
    sub->set_help_flag("-h,--help", "this text");
    AddOptions(sub, c.options, &(*values)[c.name]);
    sub->footer(CommandFooter(tool, c));
  }
  return app;
}

// The options of `specs` given on `app`, with their values.
Args Given(const CLI::App& app, const std::vector<OptionSpec>& specs,
           const std::map<std::string, std::string>& values) {
  Args a;
  for (const OptionSpec& o : specs) {
    if (o.value.empty()) {
      if (values.count(o.name) != 0) a.SetFlag(o.name);  // given, and not =false
    } else if (app.count("--" + o.name) != 0) {
      a.Set(o.name, values.at(o.name));
    }
  }
  return a;
}

const CommandSpec* FindCommand(const ToolSpec& tool, absl::string_view name) {
  for (const CommandSpec& c : tool.commands) {
    if (c.name == name) return &c;
  }
  return nullptr;
}

// argv[1..] in the order CLI11 takes them (last first), with "--key=" split into "--key" and "".
std::vector<std::string> CliArguments(int argc, const char* const* argv) {
  std::vector<std::string> args;
  for (int i = argc - 1; i >= 1; --i) {
    const std::string a = argv[i];
    if (a.size() > 3 && a.rfind("--", 0) == 0 && a.find('=') == a.size() - 1) {
      args.push_back("");
      args.push_back(a.substr(0, a.size() - 1));
    } else {
      args.push_back(a);
    }
  }
  return args;
}

// True when -h/--help was given to `app` or to a command it parsed.
bool HelpGiven(const CLI::App& app) {
  if (app.get_help_ptr() != nullptr && app.get_help_ptr()->count() > 0) return true;
  for (const CLI::App* sub : app.get_subcommands()) {
    if (HelpGiven(*sub)) return true;
  }
  return false;
}

// INVALID_ARGUMENT naming the first argument `app` (or a command it parsed) did not take; OK when
// it took them all.
absl::Status Unexpected(const CLI::App& app) {
  const std::vector<std::string> extra = app.remaining(true);
  if (extra.empty()) return absl::OkStatus();
  const std::string& first = extra.front();
  if (first.size() > 1 && first[0] == '-') {
    return absl::InvalidArgumentError(
        absl::StrCat("unknown flag ", first.substr(0, first.find('='))));
  }
  return absl::InvalidArgumentError(absl::StrCat("unexpected argument '", first, "'"));
}

}  // namespace

void ApplyCliConventions(CLI::App* app) {
  app->set_help_flag("-h,--help", "this text");
  // A flag given twice: the last one counts (as in a script that appends an override).
  app->option_defaults()->multi_option_policy(CLI::MultiOptionPolicy::TakeLast);
  app->get_formatter()->column_width(30);
  app->get_formatter()->label("SUBCOMMAND", "COMMAND");
  app->allow_extras();  // named by ParseWithCli
}

absl::StatusOr<CliRequest> ParseWithCli(CLI::App* app, int argc, const char* const* argv) {
  try {
    std::vector<std::string> args = CliArguments(argc, argv);
    app->parse(args);
  } catch (const CLI::CallForHelp&) {
    return CliRequest::kHelp;
  } catch (const CLI::CallForVersion&) {
    return CliRequest::kVersion;
  } catch (const CLI::ParseError& e) {
    // --help wins over a bad value of another flag (checked before help is), and an unknown
    // flag (often a misspelt required one) over a missing one.
    if (HelpGiven(*app)) return CliRequest::kHelp;
    if (absl::Status s = Unexpected(*app); !s.ok()) return s;
    return absl::InvalidArgumentError(e.what());
  } catch (const std::exception& e) {
    return absl::InternalError(absl::StrCat("flag parser: ", e.what()));
  } catch (...) {
    return absl::InternalError("flag parser: unknown exception");
  }
  if (absl::Status s = Unexpected(*app); !s.ok()) return s;
  return CliRequest::kRun;
}

std::string HelpText(const ToolSpec& tool, absl::string_view command) {
  Values values;
  const auto app = MakeApp(tool, "", &values);
  if (FindCommand(tool, command) == nullptr) return app->help();
  return app->get_subcommand(std::string(command))->help(tool.program);
}

absl::StatusOr<CommandLine> ParseCommandLine(const ToolSpec& tool, const std::string& version_line,
                                             int argc, const char* const* argv) {
  CommandLine line;
  if (argc >= 2 && std::string(argv[1]) == "help") {  // `help [COMMAND]`
    line.output = HelpText(tool, argc >= 3 ? argv[2] : "");
    return line;
  }
  Values values;
  const auto app = MakeApp(tool, version_line, &values);
  auto request = ParseWithCli(app.get(), argc, argv);
  if (!request.ok()) {
    // A first word that is no command: say so, rather than "unexpected argument".
    const std::vector<std::string> extra = app->remaining(true);
    if (app->get_subcommands().empty() && !extra.empty() && extra.front()[0] != '-') {
      return absl::InvalidArgumentError(absl::StrCat("unknown command '", extra.front(), "' (`",
                                                     tool.program, " --help` lists them)"));
    }
    return request.status();
  }
  if (*request == CliRequest::kHelp) {
    line.output = app->help();  // the selected command's, else the tool's
    return line;
  }
  if (*request == CliRequest::kVersion) {
    line.output = version_line;
    return line;
  }
  const std::vector<CLI::App*> chosen = app->get_subcommands();
  if (chosen.empty()) {
    return absl::InvalidArgumentError(
        absl::StrCat("no command given (`", tool.program, " --help` lists them)"));
  }
  line.command = chosen.front()->get_name();
  line.args =
      Given(*chosen.front(), FindCommand(tool, line.command)->options, values.at(line.command));
  line.common = Given(*app, tool.common, values.at(""));
  return line;
}

}  // namespace mapalign::tools
