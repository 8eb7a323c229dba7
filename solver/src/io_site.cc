// The site TOML file of docs/formats.md: reader and writer.
//
// The reader checks the whole document and reports the problem that comes
// first in the file, so the user fixes a file top to bottom. toml++ keeps
// tables in key order, not file order; checking everything and sorting by
// line is what makes "first problem" well defined.

#include <toml++/toml.h>

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <limits>
#include <map>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "lprcal/error.h"
#include "lprcal/io.h"
#include "lprcal/site.h"

namespace lprcal {
namespace {

struct Problem {
  int line = 0;
  std::string field;
  std::string problem;
};

class Problems {
 public:
  void add(int line, std::string field, std::string problem) {
    problems_.push_back({line, std::move(field), std::move(problem)});
  }

  void throw_first(const std::string& source) const {
    if (problems_.empty()) {
      return;
    }
    // Stable: of two problems on one line the one found first is reported.
    const auto first =
        std::min_element(problems_.begin(), problems_.end(),
                         [](const Problem& a, const Problem& b) { return a.line < b.line; });
    throw InputError(source, first->line, first->field, first->problem);
  }

 private:
  std::vector<Problem> problems_;
};

int line_of(const toml::node& node) {
  return static_cast<int>(node.source().begin.line);
}
int line_of(const toml::key& key) {
  return static_cast<int>(key.source().begin.line);
}

const char* type_name(const toml::node& node) {
  switch (node.type()) {
    case toml::node_type::string:
      return "a string";
    case toml::node_type::integer:
      return "an integer";
    case toml::node_type::floating_point:
      return "a floating-point number";
    case toml::node_type::boolean:
      return "a boolean";
    case toml::node_type::table:
      return "a table";
    case toml::node_type::array:
      return "an array";
    case toml::node_type::date:
      return "a date";
    case toml::node_type::time:
      return "a time";
    case toml::node_type::date_time:
      return "a date-time";
    case toml::node_type::none:
      break;
  }
  return "nothing";
}

// Reads the keys of one TOML table. Every key the caller does not take is
// reported as unknown: a misspelt optional key must not silently fall back
// to its default (a typo in "height_m" would move a transponder).
class TableReader {
 public:
  TableReader(const toml::table& table, std::string prefix, Problems* problems)
      : table_(table), prefix_(std::move(prefix)), problems_(problems) {}

  int line() const { return line_of(table_); }

  const toml::node* take(std::string_view key) {
    known_.emplace_back(key);
    return table_.get(key);
  }

  std::optional<double> number(std::string_view key) {
    const toml::node* node = take(key);
    if (node == nullptr) {
      return std::nullopt;
    }
    double value = 0.0;
    if (const auto* floating = node->as_floating_point()) {
      value = floating->get();
    } else if (const auto* integer = node->as_integer()) {
      value = static_cast<double>(integer->get());
    } else {
      fail(*node, key, std::string("expected a number, got ") + type_name(*node));
      return std::nullopt;
    }
    if (!std::isfinite(value)) {
      fail(*node, key,
           std::string("expected a finite number, got ") + (std::isnan(value) ? "nan" : "inf"));
      return std::nullopt;
    }
    return value;
  }

  std::optional<double> required_number(std::string_view key) {
    if (table_.get(key) == nullptr) {
      problems_->add(line(), field(key), "missing required key");
      known_.emplace_back(key);
      return std::nullopt;
    }
    return number(key);
  }

  std::optional<double> positive_number(std::string_view key, bool required) {
    std::optional<double> value = required ? required_number(key) : number(key);
    if (value && *value <= 0.0) {
      fail(*table_.get(key), key, "must be > 0, got " + format_shortest(*value));
      return std::nullopt;
    }
    return value;
  }

  std::optional<std::string> string(std::string_view key) {
    const toml::node* node = take(key);
    if (node == nullptr) {
      return std::nullopt;
    }
    if (const auto* text = node->as_string()) {
      return text->get();
    }
    fail(*node, key, std::string("expected a string, got ") + type_name(*node));
    return std::nullopt;
  }

  std::optional<bool> boolean(std::string_view key) {
    const toml::node* node = take(key);
    if (node == nullptr) {
      return std::nullopt;
    }
    if (const auto* flag = node->as_boolean()) {
      return flag->get();
    }
    fail(*node, key, std::string("expected a boolean, got ") + type_name(*node));
    return std::nullopt;
  }

  // Call after taking every known key.
  void report_unknown_keys() {
    for (auto&& [key, node] : table_) {
      if (std::find(known_.begin(), known_.end(), key.str()) == known_.end()) {
        problems_->add(line_of(key), field(key.str()),
                       "unknown key (known keys: " + known_list() + ")");
      }
    }
  }

  void fail(const toml::node& node, std::string_view key, std::string problem) {
    problems_->add(line_of(node), field(key), std::move(problem));
  }

  std::string field(std::string_view key) const {
    return prefix_.empty() ? std::string(key) : prefix_ + "." + std::string(key);
  }

  static std::string format_shortest(double value) {
    char buffer[64];
    const auto result = std::to_chars(buffer, buffer + sizeof buffer, value);
    return std::string(buffer, result.ptr);
  }

 private:
  std::string known_list() const {
    std::string list;
    for (const std::string& key : known_) {
      list += list.empty() ? key : ", " + key;
    }
    return list;
  }

  const toml::table& table_;
  std::string prefix_;
  Problems* problems_;
  std::vector<std::string> known_;
};

void read_site_table(const toml::table& table, Site* site, Problems* problems) {
  TableReader reader(table, "site", problems);
  site->name = reader.string("name").value_or("");
  site->antenna_height_m = reader.required_number("antenna_height_m").value_or(0.0);
  site->transponder_height_m = reader.required_number("transponder_height_m").value_or(0.0);
  site->tolerance_m = reader.positive_number("tolerance_m", true).value_or(0.0);
  site->range_sigma_m =
      reader.positive_number("range_sigma_m", false).value_or(site->range_sigma_m);
  reader.report_unknown_keys();
}

void read_transponders(const toml::node& node, Site* site, Problems* problems) {
  const toml::array* entries = node.as_array();
  if (entries == nullptr) {
    problems->add(
        line_of(node), "transponder",
        std::string("expected an array of tables ([[transponder]]), got ") + type_name(node));
    return;
  }
  std::map<int, int> first_line_of_id;
  for (const toml::node& entry : *entries) {
    const toml::table* table = entry.as_table();
    if (table == nullptr) {
      problems->add(line_of(entry), "transponder",
                    std::string("expected a table ([[transponder]]), got ") + type_name(entry));
      continue;
    }
    TableReader reader(*table, "transponder", problems);
    TransponderSpec spec;
    spec.source_line = reader.line();
    const toml::node* id = reader.take("id");
    bool id_valid = false;
    if (id == nullptr) {
      problems->add(reader.line(), "transponder.id", "missing required key");
    } else if (const auto* integer = id->as_integer()) {
      spec.source_line = line_of(*id);
      const std::int64_t value = integer->get();
      if (value < 0 || value > std::numeric_limits<std::int32_t>::max()) {
        reader.fail(*id, "id", "must be between 0 and 2147483647, got " + std::to_string(value));
      } else {
        spec.id = static_cast<int>(value);
        id_valid = true;
      }
    } else {
      reader.fail(*id, "id", std::string("expected an integer, got ") + type_name(*id));
    }
    spec.x_m = reader.number("x_m");
    spec.y_m = reader.number("y_m");
    spec.height_m = reader.number("height_m");
    reader.report_unknown_keys();

    if (id_valid) {
      const auto [it, inserted] = first_line_of_id.try_emplace(spec.id, spec.source_line);
      if (!inserted) {
        reader.fail(*id, "id",
                    "transponder " + std::to_string(spec.id) + " is listed twice (first on line " +
                        std::to_string(it->second) + ")");
      }
    }
    site->transponders.push_back(spec);
  }
}

// [calibration]: which constant range errors the solver estimates.
void read_calibration_table(const toml::node& node, Site* site, Problems* problems) {
  const toml::table* table = node.as_table();
  if (table == nullptr) {
    problems->add(line_of(node), "calibration",
                  std::string("expected a table, got ") + type_name(node));
    return;
  }
  TableReader reader(*table, "calibration", problems);
  if (const std::optional<std::string> offset = reader.string("range_offset")) {
    if (*offset == "none") {
      site->range_offset = RangeOffsetModel::kNone;
    } else if (*offset == "global") {
      site->range_offset = RangeOffsetModel::kGlobal;
    } else if (*offset == "per_transponder") {
      site->range_offset = RangeOffsetModel::kPerTransponder;
    } else if (*offset == "per_drive") {
      site->range_offset = RangeOffsetModel::kPerDrive;
    } else {
      reader.fail(*table->get("range_offset"), "range_offset",
                  "expected \"none\", \"global\", \"per_transponder\" or \"per_drive\", got \"" +
                      *offset + "\"");
    }
  }
  site->range_scale = reader.boolean("range_scale").value_or(false);
  reader.report_unknown_keys();
}

std::string format_number(double value) {
  std::string text = TableReader::format_shortest(value);
  // TOML reads "17" as an integer; the reader would accept it, but "-0" would
  // lose its sign, so every number is written as a float.
  if (text.find_first_of(".en") == std::string::npos) {
    text += ".0";
  }
  return text;
}

std::string format_string(std::string_view text) {
  std::string quoted = "\"";
  for (const char c : text) {
    switch (c) {
      case '"':
        quoted += "\\\"";
        break;
      case '\\':
        quoted += "\\\\";
        break;
      case '\n':
        quoted += "\\n";
        break;
      case '\t':
        quoted += "\\t";
        break;
      case '\r':
        quoted += "\\r";
        break;
      default:
        if (static_cast<unsigned char>(c) < 0x20 || c == 0x7f) {
          char escape[8];
          const auto result =
              std::to_chars(escape, escape + sizeof escape,
                            static_cast<unsigned>(static_cast<unsigned char>(c)), 16);
          quoted += "\\u";
          quoted.append(static_cast<std::size_t>(4 - (result.ptr - escape)), '0');
          quoted.append(escape, result.ptr);
        } else {
          quoted += c;
        }
    }
  }
  quoted += '"';
  return quoted;
}

}  // namespace

Site parse_site_toml(const std::string& text, const std::string& source_name) {
  toml::table root;
  try {
    root = toml::parse(std::string_view(text), std::string_view(source_name));
  } catch (const toml::parse_error& error) {
    throw InputError(source_name, static_cast<int>(error.source().begin.line), "",
                     std::string(error.description()));
  }

  Site site;
  site.source = source_name;
  Problems problems;
  for (auto&& [key, node] : root) {
    if (key == "site") {
      if (const toml::table* table = node.as_table()) {
        read_site_table(*table, &site, &problems);
      } else {
        problems.add(line_of(node), "site",
                     std::string("expected a table, got ") + type_name(node));
      }
    } else if (key == "transponder") {
      read_transponders(node, &site, &problems);
    } else if (key == "calibration") {
      read_calibration_table(node, &site, &problems);
    } else {
      problems.add(line_of(key), std::string(key.str()),
                   "unknown key (known keys: site, transponder, calibration)");
    }
  }
  if (!root.contains("site")) {
    problems.add(0, "site", "missing [site] table");
  }
  problems.throw_first(source_name);
  return site;
}

Site read_site_toml(const std::string& path) {
  return parse_site_toml(read_file(path), path);
}

std::string format_site_toml(const Site& site) {
  std::string text = "[site]\n";
  text += "name = " + format_string(site.name) + "\n";
  text += "antenna_height_m = " + format_number(site.antenna_height_m) + "\n";
  text += "transponder_height_m = " + format_number(site.transponder_height_m) + "\n";
  text += "tolerance_m = " + format_number(site.tolerance_m) + "\n";
  text += "range_sigma_m = " + format_number(site.range_sigma_m) + "\n";
  if (site.range_offset != RangeOffsetModel::kNone || site.range_scale) {
    const char* offset = site.range_offset == RangeOffsetModel::kGlobal ? "global"
                         : site.range_offset == RangeOffsetModel::kPerTransponder
                             ? "per_transponder"
                         : site.range_offset == RangeOffsetModel::kPerDrive ? "per_drive"
                                                                            : "none";
    text += "\n[calibration]\n";
    text += std::string("range_offset = \"") + offset + "\"\n";
    text += std::string("range_scale = ") + (site.range_scale ? "true" : "false") + "\n";
  }
  for (const TransponderSpec& spec : site.transponders) {
    text += "\n[[transponder]]\n";
    text += "id = " + std::to_string(spec.id) + "\n";
    if (spec.x_m) {
      text += "x_m = " + format_number(*spec.x_m) + "\n";
    }
    if (spec.y_m) {
      text += "y_m = " + format_number(*spec.y_m) + "\n";
    }
    if (spec.height_m) {
      text += "height_m = " + format_number(*spec.height_m) + "\n";
    }
  }
  return text;
}

}  // namespace lprcal
