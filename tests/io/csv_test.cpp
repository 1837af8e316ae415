// The CSV reader under every format stereoflow reads (frames.csv, truth.csv, results.csv,
// points): the header check, field counts, numbers, a torn last row, and errors that name the
// file and line.
#include "daemon/io/csv.hpp"

#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>

#include "scratch_dir_test.hpp"

namespace stereoflow {
namespace {

namespace fs = std::filesystem;

class Csv : public testing::ScratchDirTest {
 protected:
  void SetUp() override {
    ScratchDirTest::SetUp();
    fs::create_directories(dir_);
  }
  fs::path write(const std::string& name, const std::string& text) {
    const fs::path p = dir_ / name;
    std::ofstream(p, std::ios::binary) << text;
    return p;
  }
};

TEST_F(Csv, SplitKeepsEmptyFieldsAndDropsCarriageReturns) {
  EXPECT_EQ(split_csv_line("a,,b"), (std::vector<std::string>{"a", "", "b"}));
  EXPECT_EQ(split_csv_line("1,2\r"), (std::vector<std::string>{"1", "2"}));
  EXPECT_EQ(split_csv_line(""), (std::vector<std::string>{""}));
  EXPECT_EQ(split_csv_line("x,"), (std::vector<std::string>{"x", ""}));
}

TEST_F(Csv, ReadsRowsSkippingBlankLinesWithExtraHeaderColumns) {
  const fs::path p = write("a.csv", "x,y,extra\r\n1,2.5,z\r\n\r\n\n3,-4e-3,w\n");
  CsvReader csv(p, {"x", "y"});
  EXPECT_EQ(csv.columns(), 3u);
  std::vector<std::string> f;
  ASSERT_TRUE(csv.next(f));
  EXPECT_EQ(csv.to_int(f[0], "x"), 1);
  EXPECT_DOUBLE_EQ(csv.to_double(f[1], "y"), 2.5);
  EXPECT_EQ(f[2], "z");
  ASSERT_TRUE(csv.next(f));
  EXPECT_EQ(csv.where(), p.string() + ":5");  // blank lines count
  EXPECT_DOUBLE_EQ(csv.to_double(f[1], "y"), -4e-3);
  EXPECT_FALSE(csv.next(f));
}

TEST_F(Csv, AWrongHeaderNamesTheColumnsItNeeds) {
  const fs::path p = write("h.csv", "x,z\n1,2\n");
  const std::string e = error_of([&] { CsvReader(p, {"x", "y"}); });
  EXPECT_NE(e.find(p.string() + ":1"), std::string::npos) << e;
  EXPECT_NE(e.find("header must start with 'x,y'"), std::string::npos) << e;
  const fs::path empty = write("e.csv", "");
  EXPECT_NE(error_of([&] { CsvReader(empty, {"x"}); }).find("empty file"), std::string::npos);
  EXPECT_NE(error_of([&] { CsvReader(dir_ / "absent.csv", {"x"}); }).find("absent.csv"),
            std::string::npos);
}

TEST_F(Csv, AShortRowAndBadNumbersNameTheLine) {
  const fs::path p = write("b.csv", "a,b\n1,2\n3\n");
  CsvReader csv(p, {"a", "b"});
  std::vector<std::string> f;
  ASSERT_TRUE(csv.next(f));
  EXPECT_NE(error_of([&] { csv.to_int("1.5", "a"); }).find("column a: not an integer: '1.5'"),
            std::string::npos);
  EXPECT_NE(error_of([&] { csv.to_int("", "a"); }).find("not an integer"), std::string::npos);
  EXPECT_NE(error_of([&] { csv.to_double("nan", "b"); }).find("not a finite number"),
            std::string::npos);
  EXPECT_NE(error_of([&] { csv.to_double("2x", "b"); }).find(p.string() + ":2"), std::string::npos);
  const std::string e = error_of([&] { csv.next(f); });
  EXPECT_NE(e.find(p.string() + ":3: expected 2 fields, got 1"), std::string::npos) << e;
}

// A writer that appends whole rows and was killed mid-row leaves a last line without its
// newline: with Tail::kTorn it is not read, by default it is a row like any other.
TEST_F(Csv, ATornLastRowIsDroppedOnlyWhenAskedFor) {
  const fs::path p = write("t.csv", "a,b\n1,2\n3,4");
  std::vector<std::string> f;
  CsvReader torn(p, {"a", "b"}, CsvReader::Tail::kTorn);
  ASSERT_TRUE(torn.next(f));
  EXPECT_EQ(f[1], "2");
  EXPECT_FALSE(torn.next(f));
  CsvReader whole(p, {"a", "b"});
  ASSERT_TRUE(whole.next(f));
  ASSERT_TRUE(whole.next(f));
  EXPECT_EQ(f[1], "4");
  EXPECT_FALSE(whole.next(f));
}

}  // namespace
}  // namespace stereoflow
