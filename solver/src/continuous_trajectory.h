#pragma once
// The continuous-time solver behind solve() for asynchronous drives and
// drives with odometry (lprcal/trajectory.h).

#include "lprcal/drive.h"
#include "lprcal/site.h"
#include "lprcal/solve.h"
#include "lprcal/survey.h"
#include "lprcal/trajectory.h"

namespace lprcal::internal {

// True when `drive` has no cycles or odometry is given.
bool use_continuous_solver(const Drive& drive, const Odometry* odometry);

// Throws InputError for inputs that cannot be solved this way (no time
// column, too few known coordinates for a fixed frame and too few
// transponders for a free one, a scale no data can observe).
Survey solve_continuous(const Drive& drive, const Site& site, const Odometry* odometry,
                        const SolveOptions& options, const ProgressCallback& progress);

}  // namespace lprcal::internal
