#pragma once
// The refinement of a survey problem by Ceres Solver, for comparison only
// (docs/performance.md): the benchmark links Ceres, the product never does.

#include <string>

#include "block_system.h"
#include "problem.h"

namespace lprcal::bench {

struct CeresRefineResult {
  double solve_seconds = 0.0;  // ceres::Solve alone
  double build_seconds = 0.0;  // building the ceres::Problem
  int iterations = 0;
  bool converged = false;
  std::string linear_solver;
  std::string report;  // Ceres' one-line summary
};

// Robust range residuals |T - B| - r (slant range, the transponder's height
// difference) with Ceres' CauchyLoss(cauchy_scale_m), over the observations
// `active` uses; coordinates `active` does not free are constant. The
// positions are eliminated first (Schur ordering), DENSE_SCHUR or
// SPARSE_SCHUR, one thread, Ceres' default tolerances. Refines `state` in place.
CeresRefineResult ceres_refine(const internal::Problem& problem, const internal::ActiveSet& active,
                               double cauchy_scale_m, bool sparse, internal::State* state);

}  // namespace lprcal::bench
