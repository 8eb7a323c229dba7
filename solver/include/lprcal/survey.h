#pragma once
// What a calibration produces: the transponder table, the reconstructed
// drive and a summary that says how the solve went.

#include <cstdint>
#include <string>
#include <vector>

#include "lprcal/drive.h"

namespace lprcal {

enum class TransponderStatus {
  kKnown,         // every coordinate was given in the site file
  kOk,            // 95 % error radius within the site tolerance
  kPoor,          // located, but the 95 % error radius exceeds the tolerance
  kUnobservable,  // the drive does not determine it: no position reported
  // The drive determines it up to its mirror image about the track that saw
  // it (a straight drive): both candidates are reported, neither is surveyed.
  kAmbiguous,
  // Its ranges agree on two places: it was moved during the drive, or its id
  // was exchanged with another transponder's. (x_m, y_m) is the place the
  // solve kept, (x_alt_m, y_alt_m) the one its rejected ranges agree on;
  // neither is surveyed.
  kConflicting,
};
const char* to_string(TransponderStatus status);

struct TransponderResult {
  int id = 0;
  double x_m = kNotGiven;
  double y_m = kNotGiven;
  double z_m = kNotGiven;
  double sigma_x_m = kNotGiven;
  double sigma_y_m = kNotGiven;
  double cov_xy_m2 = kNotGiven;
  double error_radius95_m = kNotGiven;
  int ranges_used = 0;
  int ranges_rejected = 0;
  double rms_residual_m = kNotGiven;
  TransponderStatus status = TransponderStatus::kUnobservable;
  // kAmbiguous: the other candidate, the mirror image that fits the ranges
  // as well as (x_m, y_m). kConflicting: the second place its rejected
  // ranges agree on. Not given for every other status.
  double x_alt_m = kNotGiven;
  double y_alt_m = kNotGiven;
};

// What the solver did with one range of the drive.
enum class RangeUse {
  kUsed,        // in the final solution
  kUnitError,   // flagged by the unit (error_code != 0): never used
  kOutlier,     // rejected by the residual test (multipath, gross error)
  kNotLocated,  // its cycle or its transponder was not located, so it could not be used
  kMultipath,   // far above its transponder's range series before the solve: never used
};
const char* to_string(RangeUse use);

// One range of the drive and its residual after the solve. Counted per
// transponder, kUsed is TransponderResult::ranges_used and kUnitError plus
// kOutlier plus kMultipath is ranges_rejected.
struct RangeResult {
  int drive_index = 0;     // index into Drive::ranges of the drive that was solved
  std::int64_t cycle = 0;  // the range's cycle and transponder, to check the drive matches
  int transponder = 0;
  // Measured minus predicted slant range, metres (a reflection, which
  // lengthens the path, makes it positive): given wherever both the cycle and
  // the transponder have a solved position, so for every used range and most
  // outliers; NaN for unit errors and ranges that were not located.
  double residual_m = kNotGiven;
  RangeUse use = RangeUse::kNotLocated;
};

struct PositionResult {
  std::int64_t cycle = 0;
  double time_s = kNotGiven;
  double x_m = kNotGiven;
  double y_m = kNotGiven;
  bool located = false;
};

enum class TerminationType {
  kConvergence,    // the objective stopped decreasing within the tolerances
  kNoConvergence,  // iteration limit reached or the start pipeline could not locate enough
  kFailure,        // numerical failure (non-finite values, singular system)
};
const char* to_string(TerminationType type);

struct Summary {
  TerminationType termination = TerminationType::kFailure;
  std::string message;
  std::string objective;      // "range" or "seed"
  std::string linear_solver;  // "dense" or "cholmod"
  int iterations = 0;         // iterations of the final refinement
  int attempts = 1;           // start-value attempts made (a retry grows from elsewhere)
  double initial_cost = 0.0;  // objective at the start values
  double final_cost = 0.0;
  double start_seconds = 0.0;   // start-value pipeline
  double refine_seconds = 0.0;  // final refinement
  double total_seconds = 0.0;
  int ranges_total = 0;
  int ranges_used = 0;
  int ranges_rejected = 0;   // by the unit or as outliers: the rows' ranges_rejected summed
  int ranges_multipath = 0;  // of those, rejected by the range-series filter before the solve
  // The estimated range calibration in words ("" if none): value +- 1 sigma.
  std::string calibration;
  int cycles_located = 0;
  int cycles_total = 0;
  int transponders_known = 0;
  int transponders_ok = 0;
  int transponders_poor = 0;
  int transponders_unobservable = 0;
  int transponders_ambiguous = 0;
  int transponders_conflicting = 0;
  double residual_rms_m = 0.0;
  double variance_factor = 1.0;  // a-posteriori (sigma0 / range_sigma)^2
  // Cycles with three or more ranges to located transponders that no position
  // explains: near zero for a consistent survey.
  double unexplained_cycle_share = 0.0;

  bool usable() const { return termination == TerminationType::kConvergence; }
  std::string one_line() const;
};

// An estimated range correction: measured = scale * true + offset.
struct RangeCalibrationResult {
  std::string name;   // "range offset" or "range scale"
  std::string scope;  // "all transponders", "transponder 7", "drive 2"
  double value = 0.0;
  double sigma = 0.0;  // 1 sigma
  std::string unit;    // "m" for offsets, "" for the scale factor
};

struct Survey {
  std::vector<TransponderResult> transponders;  // ordered by id
  std::vector<PositionResult> trajectory;       // ordered by cycle
  std::vector<RangeResult> ranges;              // one per range of the drive, in drive order
  std::vector<RangeCalibrationResult> range_calibration;  // empty: none estimated
  // Empty: the frame of the site's known coordinates. Otherwise how the free
  // frame of a site without known coordinates was fixed (docs/solver.md).
  std::string free_frame;
  Summary summary;
};

}  // namespace lprcal
