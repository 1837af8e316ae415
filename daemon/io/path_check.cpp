#include "daemon/io/path_check.hpp"

#include <system_error>

namespace stereoflow {
namespace {

namespace fs = std::filesystem;

std::string problem(const fs::path& path, fs::file_type want, const char* not_it,
                    const char* missing) {
  std::error_code ec;
  const fs::file_status st = fs::status(path, ec);
  if (st.type() == fs::file_type::not_found) return missing;
  if (ec) return "cannot examine it: " + ec.message();
  return st.type() == want ? "" : not_it;
}

}  // namespace

std::string file_problem(const fs::path& path) {
  return problem(path, fs::file_type::regular, "not a regular file", "no such file");
}

std::string directory_problem(const fs::path& path) {
  return problem(path, fs::file_type::directory, "not a directory",
                 "not a directory (it does not exist)");
}

}  // namespace stereoflow
