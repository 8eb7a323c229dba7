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

// The per-cycle pipeline behind solve() (solve.cc). The binned start of an
// asynchronous drive calls it with `test_residual_structure` false: the
// antenna moves within a bin, so a right start leaves structured residuals,
// and only the continuous solve's result is reported.
Survey solve_per_cycle(const Drive& drive, const Site& site, const SolveOptions& options,
                       const ProgressCallback& progress, bool test_residual_structure);

}  // namespace lprcal::internal
