#include "daemon/io/csv.hpp"

#include <charconv>
#include <cmath>

#include "daemon/core/input_error.hpp"
#include "daemon/io/path_check.hpp"

namespace stereoflow {

std::vector<std::string> split_csv_line(const std::string& line) {
  std::vector<std::string> out;
  std::string cur;
  for (char c : line) {
    if (c == ',') {
      out.push_back(cur);
      cur.clear();
    } else if (c != '\r') {
      cur.push_back(c);
    }
  }
  out.push_back(cur);
  return out;
}

CsvReader::CsvReader(const std::filesystem::path& path, const std::vector<std::string>& expected,
                     Tail tail)
    : path_(path), in_(path), tail_(tail) {
  if (const std::string why = file_problem(path); !why.empty())
    throw InputError(path.string(), why);
  if (!in_) throw InputError(path.string(), "cannot open for reading");
  std::string line;
  if (!std::getline(in_, line))
    throw InputError(path.string() + ":1", "empty file, expected a header");
  line_ = 1;
  header_ = split_csv_line(line);
  for (size_t i = 0; i < expected.size(); ++i) {
    if (i >= header_.size() || header_[i] != expected[i]) {
      std::string want;
      for (const auto& e : expected) want += (want.empty() ? "" : ",") + e;
      throw InputError(where(), "header must start with '" + want + "'");
    }
  }
}

bool CsvReader::next(std::vector<std::string>& fields) {
  std::string line;
  while (std::getline(in_, line)) {
    ++line_;
    if (line.empty() || line == "\r") continue;
    if (tail_ == Tail::kTorn && in_.eof()) return false;  // getline stopped at the end, not at '\n'

    fields = split_csv_line(line);
    if (fields.size() != header_.size())
      throw InputError(where(), "expected " + std::to_string(header_.size()) + " fields, got " +
                                    std::to_string(fields.size()));
    return true;
  }
  return false;
}

std::string CsvReader::where() const { return path_.string() + ":" + std::to_string(line_); }

int64_t CsvReader::to_int(const std::string& field, const char* column) const {
  int64_t v = 0;
  const auto* end = field.data() + field.size();
  const auto r = std::from_chars(field.data(), end, v);
  if (field.empty() || r.ec != std::errc() || r.ptr != end)
    throw InputError(where(),
                     std::string("column ") + column + ": not an integer: '" + field + "'");
  return v;
}

double CsvReader::to_double(const std::string& field, const char* column) const {
  size_t pos = 0;
  double v = 0;
  try {
    v = std::stod(field, &pos);
  } catch (const std::exception&) {
    pos = std::string::npos;
  }
  if (field.empty() || pos != field.size() || !std::isfinite(v))
    throw InputError(where(),
                     std::string("column ") + column + ": not a finite number: '" + field + "'");
  return v;
}

}  // namespace stereoflow
