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
  // With a fallback objective: the gain ratio below which a step, its worse
  // cycles held back, hands the rest of the run over to it; 0: only a step
  // that fails. It was 0.5 before cycles were held back (the container
  // terminal's final refinement, whose rejected steps one cycle made). With
  // them the port's first screening handed over at a step that still gained
  // (0.18) and crawled on with IRLS; at 0 it takes 9 iterations instead of
  // 15, the port 0.95x the wall, and every other figure is the same.
  double fallback_gain = 0.0;
  // A rejected step, or one that would hand the run over to the fallback, is
  // judged again with every cycle it made worse held back to a fraction of its
  // step, or to where it was (given the step's transponders a cycle's cost
  // depends on its own position alone).
  bool hold_back_worse_cycles = true;
  // After an accepted step, the cycles whose step was far longer than the
  // drive's (ten times the RMS step length) are iterated alone to their own
  // minimum, the transponders held (Objective::settle_position; Ceres calls
  // it embedded point iterations). On in solve()'s refinements of the whole
  // drive, whose tails it shortens; not in the start values' growth, where
  // it moved the loop rows of the real-world table (loop 5 1.08 -> 1.12x
  // the bound) for no time gained (docs/performance.md, stop 24).
  bool settle_outlying_cycles = false;
};

struct LmResult {
  TerminationType termination = TerminationType::kFailure;
  std::string message;
  int iterations = 0;
  double initial_cost = 0.0;
  double final_cost = 0.0;
  int fallback_iteration = 0;  // the iteration that handed over to the fallback; 0: none did
  // Steps accepted only once the cycles they made worse were held back.
  int held_back_steps = 0;
};

// `fallback`, where given, has the cost of `objective` and a safer model of it
// (RangeObjective with LossCurvature::kIrls beside kSecondOrder): from the first
// step that fails (or whose gain ratio falls below LmOptions::fallback_gain),
// its worse cycles held back, the run linearises with it instead, to the end.
LmResult levenberg_marquardt(const Problem& problem, const ActiveSet& active,
                             const Objective& objective, SchurSolver& solver,
                             const LmOptions& options, State* state,
                             const Objective* fallback = nullptr);

// Largest absolute gradient entry over the free unknowns of `system` (convergence test, tests).
double max_abs_gradient(const BlockSystem& system, const ActiveSet& active);

}  // namespace lprcal::internal
