// scripts/eval_scenarios.sh --heldout --quick (the CI subset of the held-out protocol): it
// renders, runs and scores its members, exits 0 and prints one table row per scenario and
// protocol with the median / worst decile of every metric and the share meeting every bar;
// run again over the same output it resumes (scores nothing twice).
// The bars themselves are not asserted here (docs/benchmarks.md has the held-out table).
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <iostream>
#include <filesystem>
#include <regex>
#include <sstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>

namespace {

namespace fs = std::filesystem;

struct ScriptRun {
  int status = -1;
  std::string out;
};

ScriptRun run_script(const std::string& args) {
  const std::string cmd = std::string("bash ") + STEREOFLOW_SOURCE_DIR + "/scripts/eval_scenarios.sh --bin " +
                          STEREOFLOW_BINARY_DIR + "/daemon/tools " + args + " 2>/dev/null";
  ScriptRun r;
  FILE* p = ::popen(cmd.c_str(), "r");
  if (!p) return r;
  char buf[4096];
  size_t n;
  while ((n = std::fread(buf, 1, sizeof(buf), p)) > 0) r.out.append(buf, n);
  const int st = ::pclose(p);
  r.status = WIFEXITED(st) ? WEXITSTATUS(st) : -1;
  return r;
}

std::vector<std::string> cells(const std::string& row) {
  std::vector<std::string> out;
  std::stringstream ss(row.substr(1));
  std::string c;
  while (std::getline(ss, c, '|')) {
    const size_t a = c.find_first_not_of(' '), b = c.find_last_not_of(' ');
    out.push_back(a == std::string::npos ? "" : c.substr(a, b - a + 1));
  }
  if (!out.empty() && out.back().empty()) out.pop_back();
  return out;
}

TEST(EvalScenarios, HeldoutQuickPrintsEveryScenarioAndProtocol) {
  const fs::path dir = fs::temp_directory_path() / ("stereoflow_heldout_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  const ScriptRun r = run_script("--heldout --quick --jobs 2 --out " + dir.string());
  std::cout << r.out;
  ASSERT_EQ(r.status, 0);
  std::vector<std::vector<std::string>> rows;
  std::stringstream ss(r.out);
  std::string line;
  std::vector<std::string> header;
  while (std::getline(ss, line)) {
    if (line.rfind("| scenario |", 0) == 0) header = cells(line);
    else if (line.rfind("| ", 0) == 0) rows.push_back(cells(line));
  }
  ASSERT_EQ(header.size(), 13u);
  EXPECT_EQ(header[4], "recall");
  EXPECT_EQ(header.back(), "meet every bar");
  ASSERT_EQ(rows.size(), 4u) << "water_path and no_flow_moving under paper and chord";
  const std::regex pair(R"(-?[0-9.]+ / -?[0-9.]+|–)");
  for (const auto& row : rows) {
    ASSERT_EQ(row.size(), header.size());
    EXPECT_TRUE(row[0] == "water_path" || row[0] == "no_flow_moving") << row[0];
    EXPECT_TRUE(row[1] == "paper" || row[1] == "chord") << row[1];
    EXPECT_EQ(row[2], "default");
    EXPECT_EQ(row[3], "1");
    for (size_t i = 4; i + 1 < row.size(); ++i) EXPECT_TRUE(std::regex_match(row[i], pair)) << row[i];
    const double share = std::stod(row.back());
    EXPECT_GE(share, 0.0);
    EXPECT_LE(share, 1.0);
    // The no-flow scene has an FPR and no position; the flowing one has both.
    if (row[0] == "no_flow_moving") {
      EXPECT_NE(row[5], "–");
      EXPECT_EQ(row[6], "–");
    } else {
      EXPECT_NE(row[4], "–");
      EXPECT_NE(row[6], "–");
    }
  }
  // A second run over the same --out resumes: nothing is run again, the same table.
  const ScriptRun again = run_script("--heldout --quick --out " + dir.string());
  EXPECT_EQ(again.status, 0);
  EXPECT_EQ(again.out, r.out);
  // Scored sequences keep their scene.yaml and scores, not their images.
  EXPECT_TRUE(fs::exists(dir / "seq" / "water_path" / "1000" / "scene.yaml"));
  EXPECT_FALSE(fs::exists(dir / "seq" / "water_path" / "1000" / "left"));
  EXPECT_TRUE(fs::exists(dir / "run" / "chord" / "default" / "water_path" / "1000" / "eval.json"));
  fs::remove_all(dir);
}

TEST(EvalScenarios, UnknownScenarioIsAnError) {
  EXPECT_EQ(run_script("--heldout --scenarios lava --out /nonexistent").status, 2);
}

}  // namespace
