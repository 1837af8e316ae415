// Errors caused by bad input (files, config, requests). They carry where the problem is so a
// user can fix it; programming errors use assertions instead.
#pragma once

#include <stdexcept>
#include <string>

namespace stereoflow {

/// Bad input: `where` names the file and line, key path or request field; `what()` is
/// "where: message" so it can be printed as is.
class InputError : public std::runtime_error {
 public:
  InputError(const std::string& where, const std::string& message)
      : std::runtime_error(where.empty() ? message : where + ": " + message),
        where_(where),
        message_(message) {}
  ~InputError() override;
  const std::string& where() const { return where_; }
  const std::string& message() const { return message_; }

 private:
  std::string where_;
  std::string message_;
};

}  // namespace stereoflow
