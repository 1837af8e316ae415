// scripts/eval_scenarios.sh --heldout --quick (the CI subset of the held-out protocol): it
// renders, runs and scores its members, exits 0 and prints one table row per scenario and
// protocol with the median / worst decile of every metric and the share meeting every bar,
// and a table of the stream model's scores for the flowing scene;
// run again over the same output it resumes (scores nothing twice).
// The bars themselves are not asserted here (docs/benchmarks.md has the held-out table).
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <iostream>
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
  const std::string cmd = std::string("bash ") + STEREOFLOW_SOURCE_DIR +
                          "/scripts/eval_scenarios.sh --bin " + STEREOFLOW_BINARY_DIR +
                          "/daemon/tools " + args + " 2>/dev/null";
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
  const fs::path dir =
      fs::temp_directory_path() / ("stereoflow_heldout_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  const ScriptRun r = run_script("--heldout --quick --jobs 2 --out " + dir.string());
  std::cout << r.out;
  ASSERT_EQ(r.status, 0);
  // Two tables: the detection's, then the stream model's.
  std::vector<std::vector<std::string>> tables_rows[2];
  std::vector<std::string> headers[2];
  std::stringstream ss(r.out);
  std::string line;
  int table = -1;
  while (std::getline(ss, line)) {
    if (line.rfind("| scenario |", 0) == 0) {
      ASSERT_LT(++table, 2) << line;
      headers[table] = cells(line);
    } else if (line.rfind("| ", 0) == 0 && table >= 0) {
      tables_rows[table].push_back(cells(line));
    }
  }
  const std::vector<std::string>& header = headers[0];
  const std::vector<std::vector<std::string>>& rows = tables_rows[0];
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
    for (size_t i = 4; i + 1 < row.size(); ++i)
      EXPECT_TRUE(std::regex_match(row[i], pair)) << row[i];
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
  // The stream model's table: the flowing scene only (the no-flow scene has no stream),
  // under both protocols, median / worst decile of each score.
  ASSERT_EQ(headers[1].size(), 13u);
  EXPECT_EQ(headers[1][5], "landing median (mm)");
  ASSERT_EQ(tables_rows[1].size(), 2u) << "water_path under paper and chord";
  for (const auto& row : tables_rows[1]) {
    ASSERT_EQ(row.size(), headers[1].size());
    EXPECT_EQ(row[0], "water_path");
    EXPECT_TRUE(std::regex_match(row[4], std::regex(R"([0-9]+ \([0-9]+\))"))) << row[4];
    for (size_t i = 5; i < row.size(); ++i) EXPECT_TRUE(std::regex_match(row[i], pair)) << row[i];
    EXPECT_GT(std::stoi(row[4]), 0) << "the stream frames are scored";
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
