#pragma once
// The transponder table a calibration puts into the unit, and the forms it is
// shown in: csv (the solver's table, docs/formats.md), json, lpr2db (the
// coordinate list of Symeo's LPR-2DB commissioning documentation).

#include <string>
#include <vector>

#include "lprcal/frames.h"
#include "lprcal/survey.h"

namespace lprcal {

// Entries for every transponder with a position whose status is ok or known
// (and poor when include_poor), in mm, sorted by id. Throws
// std::invalid_argument for an id the unit cannot hold or a coordinate
// outside +-2147 km.
TransponderTable table_from_survey(const Survey& survey, bool include_poor);

std::string format_table_json(const Survey& survey);
// Cell, ID, TID=(x, y, height, ex, ey, beam width) in mm; see docs/control.md.
std::string format_table_lpr2db(const Survey& survey, int cell);

struct MovedTransponder {
  int id = 0;
  double distance_m = 0.0;   // between the unit's entry and the calibration
  double allowance_m = 0.0;  // tolerance + this transponder's 95 % radius
};
// Transponders of `survey` that lie farther from their entry in `unit_table`
// than `tolerance_m` plus their own 95 % error radius (beyond what any
// peer's uncertainty could explain), ordered by distance, largest first.
std::vector<MovedTransponder> moved_transponders(const Survey& survey,
                                                 const TransponderTable& unit_table,
                                                 double tolerance_m);

}  // namespace lprcal
