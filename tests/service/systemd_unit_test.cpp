// systemd/stereoflowd.service checked offline with systemd's own tools: `systemd-analyze
// verify` (syntax, directives, the executable) and `systemd-analyze security --offline=yes`
// (sandbox exposure, required <= 2.5). Neither needs a running systemd.
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <regex>
#include <sstream>
#include <string>

#include <gtest/gtest.h>

#include "command_output.hpp"
#include "daemon/service/daemon_config.hpp"

namespace stereoflow {
namespace {

namespace fs = std::filesystem;

const fs::path kUnit = fs::path(STEREOFLOW_SOURCE_DIR) / "systemd" / "stereoflowd.service";

using testing::run_command;

std::string read_file(const fs::path& p) {
  std::ifstream in(p);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

bool have_systemd_analyze() { return run_command("command -v systemd-analyze").code == 0; }

// A copy of the unit in a temp dir whose ExecStart points at a binary that exists here (the
// daemon is not installed in /usr/local/bin on the build machine); everything else unchanged.
fs::path unit_copy_with_existing_exec() {
  const fs::path dir = fs::temp_directory_path() / ("sf_unit_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  std::string text = read_file(kUnit);
  const std::string exec = "/usr/local/bin/stereoflowd";
  const size_t at = text.find("ExecStart=" + exec);
  if (at != std::string::npos) text.replace(at + 10, exec.size(), "/bin/true");
  const fs::path copy = dir / "stereoflowd.service";
  std::ofstream(copy) << text;
  return copy;
}

TEST(SystemdUnit, DeclaresWhatTheDaemonReliesOn) {
  const std::string text = read_file(kUnit);
  ASSERT_FALSE(text.empty()) << kUnit;
  for (const char* line :
       {"Type=notify", "NotifyAccess=main", "WatchdogSec=5", "Restart=on-failure",
        "ExecStart=/usr/local/bin/stereoflowd --config /etc/stereoflow/stereoflowd.yaml",
        "ExecReload=/bin/kill -HUP $MAINPID", "SupplementaryGroups=video", "DevicePolicy=closed",
        "DeviceAllow=char-video4linux rw", "ConfigurationDirectory=stereoflow",
        "StateDirectory=stereoflow", "ProtectSystem=strict"}) {
    EXPECT_NE(text.find(std::string("\n") + line + "\n"), std::string::npos) << "missing: " << line;
  }
  // It would hide /dev/video* (the cameras are device nodes there).
  EXPECT_EQ(text.find("\nPrivateDevices=yes"), std::string::npos);
}

// Bounded resources, binds limited to the configured ports, and a crash loop that does not
// leave the service down.
TEST(SystemdUnit, BoundsResourcesBindsAndRestarts) {
  const std::string text = read_file(kUnit);
  ASSERT_FALSE(text.empty()) << kUnit;
  const auto port = [](const std::string& endpoint) {
    return endpoint.substr(endpoint.rfind(':') + 1);
  };
  const ApiConfig api;
  for (const std::string& line :
       {std::string("MemoryMax=1G"), std::string("TasksMax=128"), std::string("LimitNOFILE=1024"),
        "SocketBindAllow=tcp:" + port(api.pub_endpoint),
        "SocketBindAllow=tcp:" + port(api.control_endpoint), std::string("SocketBindDeny=any"),
        std::string("ProcSubset=pid"),
        std::string("RestrictFileSystems=@common-block @basic-api @temporary devtmpfs"),
        std::string("StartLimitIntervalSec=0"), std::string("RestartPreventExitStatus=2")}) {
    EXPECT_NE(text.find("\n" + line + "\n"), std::string::npos) << "missing: " << line;
  }
  // depth_flow.thread_nice calls setpriority, which ~@resources would refuse.
  ASSERT_GT(DepthFlowConfig{}.thread_nice, 0);
  const size_t deny = text.find("\nSystemCallFilter=~@privileged @resources\n");
  ASSERT_NE(deny, std::string::npos);
  EXPECT_NE(text.find("\nSystemCallFilter=setpriority\n", deny), std::string::npos);
}

TEST(SystemdUnit, VerifiesCleanly) {
  if (!have_systemd_analyze()) GTEST_SKIP() << "systemd-analyze not installed (package systemd)";
  const fs::path copy = unit_copy_with_existing_exec();
  const testing::CommandOutput r = run_command("systemd-analyze verify " + copy.string());
  std::printf("systemd-analyze verify: exit %d\n%s", r.code, r.out.c_str());
  EXPECT_EQ(r.code, 0) << r.out;
  // Warnings about our unit (unknown directives, bad values) count as failures too; lines
  // about other units installed on the machine do not.
  std::istringstream lines(r.out);
  for (std::string line; std::getline(lines, line);) {
    EXPECT_EQ(line.find("stereoflowd"), std::string::npos) << line;
  }
  fs::remove_all(copy.parent_path());
}

TEST(SystemdUnit, VerifyRejectsABrokenUnit) {
  // The check above can fail: the same tool flags a misspelt directive.
  if (!have_systemd_analyze()) GTEST_SKIP() << "systemd-analyze not installed (package systemd)";
  const fs::path copy = unit_copy_with_existing_exec();
  std::ofstream(copy, std::ios::app) << "\n[Service]\nWatchdogSecc=5\n";
  const testing::CommandOutput r = run_command("systemd-analyze verify " + copy.string());
  EXPECT_NE(r.out.find("WatchdogSecc"), std::string::npos) << r.out;
  fs::remove_all(copy.parent_path());
}

TEST(SystemdUnit, SecurityExposureIsAtMost2_5) {
  if (!have_systemd_analyze()) GTEST_SKIP() << "systemd-analyze not installed (package systemd)";
  const testing::CommandOutput r =
      run_command("systemd-analyze security --offline=yes --no-pager " + kUnit.string());
  std::smatch m;
  const std::regex re(R"(Overall exposure level for \S+: ([0-9]+\.[0-9]+))");
  ASSERT_TRUE(std::regex_search(r.out, m, re)) << r.out;
  const double exposure = std::stod(m[1]);
  std::printf("systemd-analyze security --offline=yes: overall exposure %.1f\n", exposure);
  RecordProperty("exposure", m[1].str());
  EXPECT_LE(exposure, 2.5) << r.out;
}

}  // namespace
}  // namespace stereoflow
