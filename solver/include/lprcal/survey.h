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
  int ranges_rejected = 0;
  int cycles_located = 0;
  int cycles_total = 0;
  int transponders_known = 0;
  int transponders_ok = 0;
  int transponders_poor = 0;
  int transponders_unobservable = 0;
  double residual_rms_m = 0.0;
  double variance_factor = 1.0;  // a-posteriori (sigma0 / range_sigma)^2
  // Cycles with three or more ranges to located transponders that no position
  // explains: near zero for a consistent survey.
  double unexplained_cycle_share = 0.0;

  bool usable() const { return termination == TerminationType::kConvergence; }
  std::string one_line() const;
};

struct Survey {
  std::vector<TransponderResult> transponders;  // ordered by id
  std::vector<PositionResult> trajectory;       // ordered by cycle
  Summary summary;
};

}  // namespace lprcal
