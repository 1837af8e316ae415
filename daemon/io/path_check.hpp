// Whether a path is a readable file or directory, without throwing: std::filesystem's
// throwing forms abort on a path that cannot be examined (EACCES under ProtectHome=yes, ELOOP,
// ENAMETOOLONG), where a configuration check must report an error instead.
#pragma once

#include <filesystem>
#include <string>

namespace stereoflow {

/// "" when `path` is a regular file (or a link to one); otherwise why not: "no such file",
/// "not a regular file", or the error examining it ("cannot examine it: Permission denied").
std::string file_problem(const std::filesystem::path& path);
/// The same for a directory ("not a directory ..." when it is missing or something else).
std::string directory_problem(const std::filesystem::path& path);

}  // namespace stereoflow
