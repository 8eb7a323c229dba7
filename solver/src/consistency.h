#pragma once
// Post-solve consistency: tells a reconstruction in a wrong local minimum
// from a right one by the structure of its residuals. The residual test and
// the unexplained-cycle test pass such reconstructions: a wrong basin fits
// the ranges it kept. (Sides a straight drive leaves open are not a wrong
// basin: ambiguity.h reports them.)

#include <string>
#include <vector>

#include "problem.h"

namespace lprcal::internal {

struct ConsistencyOptions {
  double range_sigma_m = 0.03;
  // Pooled runs test: a correct solve leaves independent residuals along the
  // drive, so the count of sign changes is near its expectation; a wrong
  // geometry leaves a smooth misfit that the ranges follow for many cycles.
  double max_runs_deficit_z = 4.5;
  // A transponder whose used residuals are this many standard errors above
  // the others' mean square: the geometry bends around it. The limit grows
  // with the number of transponders (2.5 sqrt(2 ln p), 8.9 for 600).
  double max_misfit_z = 6.0;
};

struct TransponderConsistency {
  int transponder = 0;  // index into the problem
  double runs_z = 0.0;  // its own runs test (negative: too few sign changes)
  double misfit_z = 0.0;
  int residuals = 0;
};

struct ConsistencyReport {
  // Pooled over all transponders: the Wald-Wolfowitz z of the sign changes
  // of the used residuals, each transponder's in drive order.
  double runs_z = 0.0;
  int residuals = 0;
  std::vector<TransponderConsistency> per_transponder;  // active, with residuals
  // Transponders that make the reconstruction inconsistent (empty: none),
  // worst first. A non-empty list refuses the reconstruction.
  std::vector<int> inconsistent;
  std::string reason;  // one line naming them, empty when consistent

  bool consistent() const { return inconsistent.empty(); }
};

ConsistencyReport check_consistency(const Problem& problem, const State& state,
                                    const std::vector<char>& allowed,
                                    const ConsistencyOptions& options);

}  // namespace lprcal::internal
