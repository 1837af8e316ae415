// Minimal CSV reading with file:line error reporting, for the sequence and results formats.
#pragma once

#include <cstdint>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

namespace stereoflow {

/// Reads a comma-separated file with a header line. Fields are split on ',' with no quoting
/// (none of stereoflow's formats quote). Errors name the file and line.
class CsvReader {
 public:
  /// What a last line without its newline is.
  enum class Tail {
    kRow,   ///< a row like any other (a file edited by hand)
    kTorn,  ///< a row cut short (its writer appends whole rows, each with its newline, and
            ///< was killed mid-row): not read
  };
  /// Opens `path` and checks that the header starts with the `expected` columns.
  CsvReader(const std::filesystem::path& path, const std::vector<std::string>& expected,
            Tail tail = Tail::kRow);
  /// Reads the next non-empty row into `fields`; false at the end of the file.
  bool next(std::vector<std::string>& fields);
  /// "file:line" of the row last read.
  std::string where() const;
  int64_t to_int(const std::string& field, const char* column) const;
  double to_double(const std::string& field, const char* column) const;
  size_t columns() const { return header_.size(); }

 private:
  std::filesystem::path path_;
  std::ifstream in_;
  std::vector<std::string> header_;
  Tail tail_;
  int line_ = 0;
};

/// Splits a line on commas (no quoting), trimming a trailing '\r'.
std::vector<std::string> split_csv_line(const std::string& line);

}  // namespace stereoflow
