// InputError: the one-line "FILE:LINE: field 'FIELD': PROBLEM" message.

#include "lprcal/error.h"

#include <string>
#include <utility>

namespace lprcal {
namespace {

// Messages end up in logs and terminals one per line; a stray newline or CR
// taken from the input (a field value, a parser description) must not split
// one error over several lines or overwrite what the terminal already shows.
std::string single_line(std::string text) {
  for (char& c : text) {
    if (c == '\n' || c == '\r' || c == '\t') {
      c = ' ';
    }
  }
  return text;
}

std::string describe(const std::string& file, int line, const std::string& field,
                     const std::string& problem) {
  // An in-memory source has no name; a placeholder keeps the prefix readable.
  std::string message = file.empty() ? std::string("<input>") : file;
  if (line > 0) {
    message += ':';
    message += std::to_string(line);
  }
  message += ": ";
  if (!field.empty()) {
    message += "field '";
    message += field;
    message += "': ";
  }
  message += problem;
  return single_line(std::move(message));
}

}  // namespace

InputError::InputError(std::string file, int line, std::string field, const std::string& problem)
    : std::runtime_error(describe(file, line, field, problem)),
      file_(std::move(file)),
      line_(line),
      field_(std::move(field)) {}

}  // namespace lprcal
