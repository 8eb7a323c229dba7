#pragma once
// Errors raised on bad user input. Every one names where the problem is
// (file, line, field) so the message alone lets the user fix the input.

#include <stdexcept>
#include <string>

namespace lprcal {

class InputError : public std::runtime_error {
 public:
  // `line` is 1-based; 0 means the problem concerns the file as a whole.
  InputError(std::string file, int line, std::string field, const std::string& problem);

  const std::string& file() const { return file_; }
  int line() const { return line_; }
  const std::string& field() const { return field_; }

 private:
  std::string file_;
  int line_;
  std::string field_;
};

}  // namespace lprcal
