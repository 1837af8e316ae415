// Every command-line program answers --help (and each subcommand's --help) with its usage and
// exit status 0, and refuses an option it does not know with a non-zero status.
#include <sys/wait.h>

#include <cstdio>
#include <string>
#include <utility>
#include <vector>

#include <gtest/gtest.h>

#include "command_output.hpp"

namespace {

using Output = stereoflow::testing::CommandOutput;
Output run(const std::string& cmd) { return stereoflow::testing::run_command(cmd); }

std::string exe(const std::string& rel) { return std::string(STEREOFLOW_BINARY_DIR) + "/" + rel; }

// `words`: what the help must mention besides the usage line (options, commands).
void expect_help(const std::string& cmd, const std::vector<std::string>& words) {
  const Output h = run(cmd + " --help");
  EXPECT_EQ(h.code, 0) << cmd << " --help:\n" << h.out;
  EXPECT_NE(h.out.find("Usage"), std::string::npos) << cmd << " --help:\n" << h.out;
  for (const std::string& w : words)
    EXPECT_NE(h.out.find(w), std::string::npos) << cmd << " --help lacks " << w << ":\n" << h.out;
  const Output bad = run(cmd + " --no-such-option");
  EXPECT_NE(bad.code, 0) << cmd << " --no-such-option:\n" << bad.out;
  EXPECT_NE(bad.out.find("--help"), std::string::npos) << cmd << " --no-such-option:\n" << bad.out;
}

TEST(CliHelp, Sim) { expect_help(exe("daemon/tools/stereoflow-sim"), {"--scenario", "--seed"}); }
TEST(CliHelp, Run) { expect_help(exe("daemon/tools/stereoflow-run"), {"--quiet"}); }
TEST(CliHelp, Eval) { expect_help(exe("daemon/tools/stereoflow-eval"), {}); }
TEST(CliHelp, Calibrate) { expect_help(exe("daemon/tools/stereoflow-calibrate"), {}); }
TEST(CliHelp, Export) {
  expect_help(exe("daemon/tools/stereoflow-export"), {"SEQ", "--results", "--raw-images"});
}
TEST(CliHelp, Depthflow) {
  const std::string d = exe("daemon/tools/stereoflow-depthflow");
  expect_help(d, {"sim", "eval", "family"});
  expect_help(d + " family", {"--first", "--count", "--frames"});
  expect_help(d + " sim", {"OUT", "--people", "--frames"});
  expect_help(d + " eval", {"SEQ", "--config", "--matcher", "--estimated"});
  // --help is an option, never the sequence directory.
  const Output h = run(d + " eval --help");
  EXPECT_EQ(h.out.find("--help: "), std::string::npos) << h.out;
  EXPECT_NE(run(d).code, 0) << "no command";
  EXPECT_NE(run(d + " eval").code, 0) << "no sequence";
}
TEST(CliHelp, Stereoflowd) {
  expect_help(exe("daemon/service/stereoflowd"), {"--config", "--check-config"});
}
TEST(CliHelp, Loadtest) {
  expect_help(exe("daemon/service/stereoflow-loadtest"), {"--seconds", "--right-offset-ms"});
}
TEST(CliHelp, Stereoflowctl) { expect_help(exe("client/stereoflowctl"), {"status"}); }

}  // namespace
