#pragma once
// Test helpers that need the truth: the Cramer-Rao bound of a simulated drive
// and the errors of a survey against the simulated truth.

#include <string>
#include <vector>

#include "lprcal/simulate.h"
#include "lprcal/survey.h"
#include "problem.h"

namespace lprcal::testing {

// The simulated truth as a solver state: every transponder and every cycle active.
internal::State true_state(const internal::Problem& problem, const Simulation& simulation);

struct CramerRaoBound {
  // sqrt(mean over the transponders with a free coordinate of trace(C_i)):
  // the smallest RMS position error any unbiased estimator can expect.
  double rms_m = 0.0;
  std::vector<double> per_transponder_m;  // sqrt(trace(C_i)), by transponder id order
};

// From the true geometry and the site's sigma, with the known coordinates
// held and the positions marginalised. Only ranges the noise model explains
// count (true error within 5 sigma): multipath and gross errors carry no
// information any estimator could use.
CramerRaoBound cramer_rao_bound(const Simulation& simulation);

// As cramer_rao_bound, for a simulation with real-world effects: the range
// offset and scale the site asks for are unknowns too (nuisance parameters
// that widen the bound), and the ranges are taken as polled at the cycle's
// instant (the same drive simulated with poll_share 0: the geometry differs
// by the antenna's motion within a cycle, which carries no information).
// Clean ranges are those within 5 sigma of scale * true + offset.
CramerRaoBound cramer_rao_bound_calibrated(const SimulationOptions& options);

struct SurveyErrors {
  double rms_m = 0.0;  // over transponders not fully known
  double max_m = 0.0;
  int compared = 0;
  int missing = 0;  // transponders without a position in the table
};
SurveyErrors survey_errors(const Survey& survey, const Simulation& simulation);

// The transponders of `survey` that are neither ok nor known, as
// "id status" pairs for the failure message of a test that expects none;
// empty when every row is ok or known.
std::string rows_neither_ok_nor_known(const Survey& survey);

// The best any estimator can do on this drive's noise draw: the joint
// least-squares estimate (transponders, positions, the site's offset and
// scale) on exactly the clean ranges (within 5 sigma of scale * true +
// offset, as for the bound), from the truth, on the drive simulated without
// polling. Where even it exceeds a multiple of the bound, the draw, not the
// solver, is out of it; the solve is measured against it as well.
SurveyErrors clean_range_oracle(const SimulationOptions& options);

// A typo in the site file: the last fully known transponder's x moved by
// `metres`, its entry said to be on line `line` of "site.toml". Returns it,
// or nullptr if the site knows no transponder fully.
TransponderSpec* move_known_x(Simulation* simulation, double metres, int line);

}  // namespace lprcal::testing
