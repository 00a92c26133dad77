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
  app->footer(tool.footer);
  app->set_help_flag("-h,--help", "this text; COMMAND --help: that command's own");
  std::string version = version_line;
  if (!version.empty() && version.back() == '\n') version.pop_back();
  app->set_version_flag("--version", version, "version and commit");
  // An option given twice: the last one counts (as in a script that appends an override).
  app->option_defaults()->multi_option_policy(CLI::MultiOptionPolicy::TakeLast);
  app->get_formatter()->column_width(30);
  app->get_formatter()->label("SUBCOMMAND", "COMMAND");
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

}  // namespace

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
  try {
    app->parse(argc, argv);
  } catch (const CLI::CallForHelp&) {
    line.output = app->help();  // the selected command's, else the tool's
    return line;
  } catch (const CLI::CallForVersion& e) {
    line.output = absl::StrCat(e.what(), "\n");
    return line;
  } catch (const CLI::ExtrasError& e) {
    if (app->get_subcommands().empty() && argc >= 2 && argv[1][0] != '-') {
      return absl::InvalidArgumentError(absl::StrCat("unknown command '", argv[1], "' (`",
                                                     tool.program, " --help` lists them)"));
    }
    return absl::InvalidArgumentError(e.what());
  } catch (const CLI::ParseError& e) {
    return absl::InvalidArgumentError(e.what());
  }
  const std::vector<CLI::App*> chosen = app->get_subcommands();
  if (chosen.empty()) {
    return absl::InvalidArgumentError(
        absl::StrCat("no command given (`", tool.program, " --help` lists them)"));
  }
  line.command = chosen.front()->get_name();
  line.args = Given(*chosen.front(), FindCommand(tool, line.command)->options,
                    values.at(line.command));
  line.common = Given(*app, tool.common, values.at(""));
  return line;
}

}  // namespace mapalign::tools
