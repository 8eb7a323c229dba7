#pragma once
// The site description: heights, acceptance limit and known coordinates.

#include <optional>
#include <string>
#include <vector>

namespace lprcal {

struct TransponderSpec {
  int id = 0;
  std::optional<double> x_m;  // known coordinate, fixes the survey frame
  std::optional<double> y_m;
  std::optional<double> height_m;  // overrides Site::transponder_height_m
  int source_line = 0;
};

// A transponder's position from an earlier survey (lprcal solve --prior):
// held by residuals (x - x_prior) / sigma_x, (y - y_prior) / sigma_y instead
// of exactly, so a short drive can add transponders to a surveyed site.
struct TransponderPrior {
  int id = 0;
  double x_m = 0.0;
  double y_m = 0.0;
  double sigma_x_m = 0.0;  // >= 0; 0: held exactly (a known coordinate of that survey)
  double sigma_y_m = 0.0;
  std::string source;  // the table it came from
  int source_line = 0;
};

// How the solver models constant range errors (antenna and cable delays).
// kGlobal is one offset for every range, also across several drives;
// kPerDrive one for each drive (another day's or vehicle's antenna and
// cables), the same as kGlobal for a single drive.
enum class RangeOffsetModel { kNone, kGlobal, kPerTransponder, kPerDrive };

struct Site {
  std::string source;  // file name ("" if built in memory)
  std::string name;
  double antenna_height_m = 0.0;      // H
  double transponder_height_m = 0.0;  // default h
  double tolerance_m = 0.15;          // acceptance limit per transponder (95 % radius)
  double range_sigma_m = 0.03;        // range noise, 1 sigma
  // [calibration] of the site file: range errors estimated as unknowns.
  RangeOffsetModel range_offset = RangeOffsetModel::kNone;
  bool range_scale = false;
  std::vector<TransponderSpec> transponders;
  // Earlier surveys' positions (docs/solver.md, "Priors"); empty unless --prior.
  std::vector<TransponderPrior> priors;

  const TransponderSpec* find(int id) const {
    for (const auto& t : transponders) {
      if (t.id == id) {
        return &t;
      }
    }
    return nullptr;
  }
  double height_of(int id) const {
    const TransponderSpec* t = find(id);
    return (t != nullptr && t->height_m) ? *t->height_m : transponder_height_m;
  }
};

}  // namespace lprcal
