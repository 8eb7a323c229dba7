// calibration.json: the range calibration a solve estimated, next to the table.

#include <charconv>
#include <cmath>
#include <cstdio>
#include <string>

#include "lprcal/io.h"

namespace lprcal {
namespace {

std::string json_string(const std::string& text) {
  std::string quoted = "\"";
  for (const char c : text) {
    if (c == '"' || c == '\\') {
      quoted += '\\';
      quoted += c;
    } else if (static_cast<unsigned char>(c) < 0x20) {
      char escape[8];
      std::snprintf(escape, sizeof escape, "\\u%04x", static_cast<unsigned>(c));
      quoted += escape;
    } else {
      quoted += c;
    }
  }
  return quoted + "\"";
}

// Shortest text that reads back to the same double; JSON has no NaN: null.
std::string json_number(double value) {
  if (!std::isfinite(value)) {
    return "null";
  }
  char buffer[64];
  const auto result = std::to_chars(buffer, buffer + sizeof buffer, value);
  return std::string(buffer, result.ptr);
}

}  // namespace

std::string format_calibration_json(const Survey& survey) {
  std::string text = "{\n  \"model\": \"measured = scale * true + offset\",\n  \"estimates\": [";
  for (std::size_t i = 0; i < survey.range_calibration.size(); ++i) {
    const RangeCalibrationResult& r = survey.range_calibration[i];
    text += i == 0 ? "\n" : ",\n";
    text += "    {\"name\": " + json_string(r.name) + ", \"scope\": " + json_string(r.scope) +
            ", \"value\": " + json_number(r.value) + ", \"sigma\": " + json_number(r.sigma) +
            ", \"unit\": " + json_string(r.unit) + "}";
  }
  text += survey.range_calibration.empty() ? "]\n}\n" : "\n  ]\n}\n";
  return text;
}

}  // namespace lprcal
