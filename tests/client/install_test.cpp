// The installed client package: `cmake --install --component client` into a temporary prefix,
// then the example planner configured and built against it with find_package(stereoflow) and
// run against the real daemon. One test, because configuring and building take a while.
#include <filesystem>
#include <fstream>
#include <regex>
#include <string>

#include <gtest/gtest.h>

#include "daemon_process.hpp"

namespace stereoflow::client {
namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;
using testing::run_process;
using testing::TempDir;

fs::path find_file(const fs::path& root, const std::string& name) {
  for (const auto& e : fs::recursive_directory_iterator(root)) {
    if (e.path().filename() == name) return e.path();
  }
  return {};
}

TEST(ClientInstall, FindPackageBuildsTheExamplePlannerFromAnInstalledPrefix) {
  TempDir tmp;
  const fs::path prefix = tmp.path() / "prefix";
  const auto inst = run_process({STEREOFLOW_CMAKE_COMMAND, "--install", STEREOFLOW_BINARY_DIR,
                                 "--component", "client", "--prefix", prefix.string()},
                                tmp.path(), 120s);
  ASSERT_EQ(inst.exit_code, 0) << inst.out << inst.err;

  // Headers, the shared library and the CMake package are there; nothing of the daemon.
  ASSERT_TRUE(fs::exists(prefix / "include/stereoflow/client.hpp"));
  ASSERT_TRUE(fs::exists(prefix / "include/stereoflow/client_types.hpp"));
  EXPECT_FALSE(find_file(prefix, "libstereoflow_client.so").empty());
  EXPECT_FALSE(find_file(prefix, "stereoflowConfig.cmake").empty());
  EXPECT_FALSE(find_file(prefix, "stereoflowTargets.cmake").empty());
  EXPECT_FALSE(fs::exists(prefix / "bin/stereoflowd"));

  // The public headers name neither ZeroMQ, protobuf nor the daemon's headers.
  const std::regex private_include(
      R"(#include\s*[<"](zmq|google/protobuf|daemon/|stereoflow/v1/))");
  for (const auto& e : fs::directory_iterator(prefix / "include/stereoflow")) {
    const std::string text = testing::read_file(e.path());
    EXPECT_FALSE(std::regex_search(text, private_include)) << e.path();
  }

  const fs::path example = prefix / "share/stereoflow/examples/planner";
  ASSERT_TRUE(fs::exists(example / "CMakeLists.txt"));
  const fs::path build = tmp.path() / "build";
  const auto cfg =
      run_process({STEREOFLOW_CMAKE_COMMAND, "-S", example.string(), "-B", build.string(),
                   "-DCMAKE_BUILD_TYPE=Release", "-DCMAKE_PREFIX_PATH=" + prefix.string()},
                  tmp.path(), 180s);
  ASSERT_EQ(cfg.exit_code, 0) << cfg.out << cfg.err;
  const auto bld = run_process({STEREOFLOW_CMAKE_COMMAND, "--build", build.string(), "-j", "2"},
                               tmp.path(), 300s);
  ASSERT_EQ(bld.exit_code, 0) << bld.out << bld.err;
  const fs::path planner = build / "planner";
  ASSERT_TRUE(fs::exists(planner));

  // The planner built from the installed package talks to a real daemon.
  testing::DaemonProcess d;
  if (!d.skip_reason().empty()) GTEST_SKIP() << d.skip_reason();
  ASSERT_TRUE(d.wait_ready()) << d.log();
  const auto run =
      run_process({planner.string(), "--pub", d.pub(), "--control", d.control(), "--seconds", "2"},
                  tmp.path(), 30s);
  EXPECT_EQ(run.exit_code, 0) << run.out << run.err;
  EXPECT_NE(run.out.find("ROI version"), std::string::npos) << run.out;
  EXPECT_NE(run.out.find("updates received"), std::string::npos) << run.out;
}

}  // namespace
}  // namespace stereoflow::client
