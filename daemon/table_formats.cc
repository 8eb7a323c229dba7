#include "table_formats.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <stdexcept>

namespace lprcal {
namespace {

std::int32_t to_mm(double metres, int id, const char* field) {
  const double mm = std::round(metres * 1000.0);
  if (!std::isfinite(mm) || std::fabs(mm) > 2147483647.0) {
    throw std::invalid_argument("transponder " + std::to_string(id) + ": " + field +
                                " cannot be written to the unit in mm");
  }
  return static_cast<std::int32_t>(mm);
}

bool has_position(const TransponderResult& t) {
  return std::isfinite(t.x_m) && std::isfinite(t.y_m);
}

nlohmann::json number_or_null(double v) {
  return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr);
}

}  // namespace

TransponderTable table_from_survey(const Survey& survey, bool include_poor) {
  TransponderTable table;
  for (const TransponderResult& t : survey.transponders) {
    const bool wanted = t.status == TransponderStatus::kOk ||
                        t.status == TransponderStatus::kKnown ||
                        (include_poor && t.status == TransponderStatus::kPoor);
    if (!wanted || !has_position(t)) {
      continue;
    }
    if (t.id < 1 || t.id > 65534) {
      throw std::invalid_argument("transponder " + std::to_string(t.id) +
                                  ": the unit holds ids 1..65534 only");
    }
    TableEntry entry;
    entry.transponder = static_cast<std::uint16_t>(t.id);
    entry.x_mm = to_mm(t.x_m, t.id, "x");
    entry.y_mm = to_mm(t.y_m, t.id, "y");
    entry.height_mm = to_mm(std::isfinite(t.z_m) ? t.z_m : 0.0, t.id, "height");
    table.push_back(entry);
  }
  std::sort(table.begin(), table.end(),
            [](const TableEntry& a, const TableEntry& b) { return a.transponder < b.transponder; });
  return table;
}

std::string format_table_json(const Survey& survey) {
  nlohmann::json rows = nlohmann::json::array();
  for (const TransponderResult& t : survey.transponders) {
    rows.push_back({{"transponder", t.id},
                    {"status", to_string(t.status)},
                    {"x_m", number_or_null(t.x_m)},
                    {"y_m", number_or_null(t.y_m)},
                    {"z_m", number_or_null(t.z_m)},
                    {"error_radius95_m", number_or_null(t.error_radius95_m)},
                    {"ranges_used", t.ranges_used},
                    {"ranges_rejected", t.ranges_rejected}});
  }
  return nlohmann::json({{"summary", survey.summary.one_line()}, {"transponders", rows}}).dump(2) +
         "\n";
}

std::string format_table_lpr2db(const Survey& survey, int cell) {
  std::string out =
      "; LPR-2DB transponder coordinates from lprcal\n"
      "; Cell ID TID=(x, y, height, direction x, direction y, beam width), mm\n"
      "; direction and beam width are not surveyed: take them from the installation plan\n"
      "[Coordinates]\n";
  char line[160];
  for (const TableEntry& e : table_from_survey(survey, false)) {
    std::snprintf(line, sizeof line, "%d %u T%u=(%d, %d, %d, , , )\n", cell, e.transponder,
                  e.transponder, e.x_mm, e.y_mm, e.height_mm);
    out += line;
  }
  return out;
}

std::vector<MovedTransponder> moved_transponders(const Survey& survey,
                                                 const TransponderTable& unit_table,
                                                 double tolerance_m) {
  std::vector<MovedTransponder> moved;
  for (const TransponderResult& t : survey.transponders) {
    // An ambiguous position may be the mirror image, and a conflicting one
    // is already reported as from two places: no evidence of a move here.
    if (!has_position(t) || t.status == TransponderStatus::kAmbiguous ||
        t.status == TransponderStatus::kConflicting) {
      continue;
    }
    const auto entry = std::find_if(unit_table.begin(), unit_table.end(),
                                    [&](const TableEntry& e) { return e.transponder == t.id; });
    if (entry == unit_table.end()) {
      continue;
    }
    const double distance = std::hypot(t.x_m - entry->x_mm / 1000.0, t.y_m - entry->y_mm / 1000.0);
    const double radius = std::isfinite(t.error_radius95_m) ? t.error_radius95_m : 0.0;
    const double allowance = tolerance_m + radius;
    if (distance > allowance) {
      moved.push_back({t.id, distance, allowance});
    }
  }
  std::sort(moved.begin(), moved.end(), [](const MovedTransponder& a, const MovedTransponder& b) {
    return a.distance_m > b.distance_m;
  });
  return moved;
}

}  // namespace lprcal
