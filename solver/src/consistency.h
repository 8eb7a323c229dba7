#pragma once
// Post-solve consistency: tells a reconstruction in a wrong local minimum
// from a right one by the structure of its residuals, and finds transponders
// whose side of the drive the ranges cannot decide. The residual test and the
// unexplained-cycle test both pass such reconstructions: a wrong basin fits
// the ranges it kept, and a mirror image fits all of them.

#include <string>
#include <vector>

#include "problem.h"

namespace lprcal::internal {

struct ConsistencyOptions {
  double range_sigma_m = 0.03;
  double loss_scale_m = 0.09;  // of the robust refinement: the mirror fits use it
  // Pooled runs test: a correct solve leaves independent residuals along the
  // drive, so the count of sign changes is near its expectation; a wrong
  // geometry leaves a smooth misfit that the ranges follow for many cycles.
  double max_runs_deficit_z = 4.5;
  // A transponder whose used residuals are this many standard errors above
  // the others' mean square: the geometry bends around it. The limit grows
  // with the number of transponders (2.5 sqrt(2 ln p), 8.9 for 600).
  double max_misfit_z = 6.0;
  // A mirror image this close in chi-square to the reported position is
  // indistinguishable by the ranges (25: five sigma).
  double min_mirror_chi2 = 25.0;
  // ... and this much per range of the transponder: on average each of its
  // ranges must speak against the image by a standard deviation.
  double min_mirror_chi2_per_range = 0.8;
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
  // Free transponders whose mirror image across the line of the positions
  // that see them fits the ranges as well: placed, but on a side the drive
  // does not decide. Not a wrong reconstruction, but never `ok`.
  std::vector<int> undecided_side;
  std::vector<double> mirror_distance_m;  // per entry of undecided_side

  bool consistent() const { return inconsistent.empty(); }
};

ConsistencyReport check_consistency(const Problem& problem, const State& state,
                                    const std::vector<char>& allowed,
                                    const ConsistencyOptions& options);

}  // namespace lprcal::internal
