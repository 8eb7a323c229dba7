#pragma once
// Levenberg-Marquardt / trust-region Newton over a BlockSystem objective:
// the step solves (H + lambda diag H) d = -g by Schur elimination of the
// positions, and lambda follows the gain ratio (Nielsen's update).

#include <string>

#include "block_system.h"
#include "lprcal/survey.h"
#include "objectives.h"

namespace lprcal::internal {

struct LmOptions {
  int max_iterations = 200;
  // Relative decrease of the cost; never below epsilon times the number of
  // terms, the rounding of the cost itself.
  double function_tolerance = 1e-12;
  double parameter_tolerance = 1e-10;
  double gradient_tolerance = 1e-12;  // max |g| relative to the initial max |g|
  double initial_lambda = 1e-4;
};

struct LmResult {
  TerminationType termination = TerminationType::kFailure;
  std::string message;
  int iterations = 0;
  double initial_cost = 0.0;
  double final_cost = 0.0;
};

LmResult levenberg_marquardt(const Problem& problem, const ActiveSet& active,
                             const Objective& objective, SchurSolver& solver,
                             const LmOptions& options, State* state);

// Largest absolute gradient entry over the free unknowns of `system` (convergence test, tests).
double max_abs_gradient(const BlockSystem& system, const ActiveSet& active);

}  // namespace lprcal::internal
