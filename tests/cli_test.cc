// tools/common/cli.h: the command lines of mapalign and mapalign-client, parsed by CLI11.
#include "tools/common/cli.h"

#include <gtest/gtest.h>

#include <CLI/CLI.hpp>
#include <string>
#include <vector>

namespace mapalign::tools {
namespace {

ToolSpec Tool() {
  ToolSpec t;
  t.program = "tool";
  t.description = "tool: a test tool.";
  t.common = {{"server", "HOST:PORT", "the server"}, {"tls", "", "use TLS"}};
  t.footer = "Exit codes: 0 success, 2 bad input.";
  t.commands = {{"align",
                 "aligns a sub-map",
                 "More on aligning.",
                 "tool align --submap s.pcd",
                 {{"submap", "FILE", "the sub-map"},
                  {"voxel-size", "M", "the voxel [m]"},
                  {"json", "", "JSON output"}}},
                {"maps", "lists the maps", "", "tool maps", {}}};
  return t;
}

absl::StatusOr<CommandLine> Parse(std::vector<std::string> words) {
  words.insert(words.begin(), "tool");
  std::vector<const char*> argv;
  for (const std::string& w : words) argv.push_back(w.c_str());
  return ParseCommandLine(Tool(), "tool 1.0 (commit abc)\n", static_cast<int>(argv.size()),
                          argv.data());
}

TEST(CliTest, ValuesFlagsAndCommonOptionsOnEitherSide) {
  auto line = Parse({"--server", "a:1", "align", "--submap=s.pcd", "--voxel-size", "0.5", "--json",
                     "--tls", "--voxel-size", "0.25"});
  ASSERT_TRUE(line.ok()) << line.status();
  EXPECT_TRUE(line->output.empty());
  EXPECT_EQ(line->command, "align");
  EXPECT_EQ(line->args.Get("submap").value_or(""), "s.pcd");
  EXPECT_EQ(*line->args.GetDouble("voxel-size", 0.0), 0.25);  // the last one counts
  EXPECT_TRUE(line->args.Has("json"));
  EXPECT_FALSE(line->args.Has("tls"));
  EXPECT_EQ(line->common.Get("server").value_or(""), "a:1");
  EXPECT_TRUE(line->common.Has("tls"));
  // A flag may say =true or =false.
  auto off = Parse({"align", "--json=false", "--tls=true"});
  ASSERT_TRUE(off.ok()) << off.status();
  EXPECT_FALSE(off->args.Has("json"));
  EXPECT_TRUE(off->common.Has("tls"));
  // Negative numbers are values, not options.
  auto negative = Parse({"align", "--voxel-size", "-1"});
  ASSERT_TRUE(negative.ok()) << negative.status();
  EXPECT_EQ(*negative->args.GetDouble("voxel-size", 0.0), -1.0);
}

TEST(CliTest, BadCommandLinesAreInvalidArgument) {
  for (const std::vector<std::string>& words :
       std::vector<std::vector<std::string>>{{},
                                             {"frobnicate"},
                                             {"align", "--bogus"},
                                             {"align", "--submap"},
                                             {"align", "stray"},
                                             {"align", "--json=maybe"},
                                             {"maps", "--submap", "s.pcd"}}) {
    auto line = Parse(words);
    std::string joined;
    for (const auto& w : words) joined += w + " ";
    ASSERT_FALSE(line.ok()) << joined;
    EXPECT_EQ(line.status().code(), absl::StatusCode::kInvalidArgument) << joined;
    EXPECT_FALSE(line.status().message().empty());
  }
  EXPECT_NE(Parse({"frobnicate"}).status().message().find("unknown command 'frobnicate'"),
            std::string::npos);
}

TEST(CliTest, HelpAndVersion) {
  for (const std::vector<std::string>& words : std::vector<std::vector<std::string>>{
           {"align", "--help"}, {"align", "--submap", "x", "-h"}, {"help", "align"}}) {
    auto line = Parse(words);
    ASSERT_TRUE(line.ok()) << line.status();
    const std::string& h = line->output;
    for (const char* want :
         {"aligns a sub-map", "Usage: tool align", "--submap FILE", "--voxel-size M", "--json",
          "More on aligning.", "Example:\n  tool align --submap s.pcd", "--server", "Exit codes"}) {
      EXPECT_NE(h.find(want), std::string::npos) << want << "\n" << h;
    }
    EXPECT_EQ(h.find("lists the maps"), std::string::npos) << h;
  }
  for (const std::vector<std::string>& words :
       std::vector<std::vector<std::string>>{{"--help"}, {"help"}}) {
    auto line = Parse(words);
    ASSERT_TRUE(line.ok()) << line.status();
    for (const char* want : {"tool: a test tool.", "align", "aligns a sub-map", "maps",
                             "lists the maps", "--server HOST:PORT", "Exit codes"}) {
      EXPECT_NE(line->output.find(want), std::string::npos) << want << "\n" << line->output;
    }
  }
  auto version = Parse({"--version"});
  ASSERT_TRUE(version.ok()) << version.status();
  EXPECT_EQ(version->output, "tool 1.0 (commit abc)\n");
  EXPECT_EQ(HelpText(Tool(), "align"), Parse({"align", "--help"})->output);
}

// The conventions every binary's parser shares (the server's and mapalign-load's too).
TEST(CliTest, ParseWithCliConventions) {
  const auto parse = [](std::vector<std::string> words, std::string* name, int* n) {
    CLI::App app("", "prog");
    ApplyCliConventions(&app);
    app.add_option("--name", *name)->required();
    app.add_option("--n", *n)->check(CLI::Range(1, 9));
    words.insert(words.begin(), "prog");
    std::vector<const char*> argv;
    for (const std::string& w : words) argv.push_back(w.c_str());
    return ParseWithCli(&app, static_cast<int>(argv.size()), argv.data());
  };
  std::string name;
  int n = 0;
  auto r = parse({"--name", "a", "--n", "2", "--name", "b"}, &name, &n);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_EQ(*r, CliRequest::kRun);
  EXPECT_EQ(name, "b");  // the last one counts
  EXPECT_EQ(n, 2);
  // An empty --key= is an empty value, not the next argument.
  r = parse({"--name=", "--n", "3"}, &name, &n);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_EQ(name, "");
  EXPECT_EQ(n, 3);
  // An unknown flag is named, also when a required one is missing (a misspelling).
  r = parse({"--nmae", "a"}, &name, &n);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(r.status().message(), "unknown flag --nmae");
  r = parse({"--name", "a", "stray"}, &name, &n);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().message(), "unexpected argument 'stray'");
  r = parse({"--name", "a", "--n", "12"}, &name, &n);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(r.status().message().find("--n"), std::string::npos) << r.status();
  // --help wins over anything else wrong on the line.
  r = parse({"--n", "12", "--bogus", "--help"}, &name, &n);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_EQ(*r, CliRequest::kHelp);
}

}  // namespace
}  // namespace mapalign::tools
