#pragma once
// The survey solver's entry point: Drive + Site -> Survey.

#include <functional>
#include <string>

#include "lprcal/drive.h"
#include "lprcal/site.h"
#include "lprcal/survey.h"
#include "lprcal/trajectory.h"

namespace lprcal {

enum class Objective {
  kRange,  // robust range residuals, known coordinates eliminated (default)
  kSeed,   // the paper's F: weighted squared-range residuals + gamma-quartic penalty
};
enum class Loss { kCauchy, kHuber, kNone };
enum class LinearSolverType { kAutomatic, kDense, kCholmod };

const char* to_string(Objective objective);
const char* to_string(Loss loss);
const char* to_string(LinearSolverType type);

struct SolveOptions {
  Objective objective = Objective::kRange;
  Loss loss = Loss::kCauchy;
  // Robust loss scale in multiples of Site::range_sigma_m.
  double loss_scale_sigmas = 3.0;
  // Residuals beyond this many (robust) sigmas are rejected before the final solve.
  double reject_sigmas = 4.0;
  int max_iterations = 200;
  double function_tolerance = 1e-12;  // relative decrease of the cost
  double parameter_tolerance = 1e-9;  // step norm relative to the parameter norm
  // Weight of the quartic known-coordinate penalty of the seed objective.
  double seed_gamma = 1e10;
  LinearSolverType linear_solver = LinearSolverType::kAutomatic;
  // Reduced systems with more free coordinates than this use CHOLMOD.
  int dense_limit = 600;
  int threads = 0;  // 0: hardware concurrency
  // The continuous-time model of asynchronous drives and odometry.
  TrajectoryOptions trajectory;

  // Empty if valid; otherwise "field: what is wrong".
  std::string validate() const;
};

// Progress of a long solve: stage name and fraction done in [0, 1].
using ProgressCallback = std::function<void(const std::string& stage, double fraction)>;

// Validates the inputs against each other (throws InputError naming the site or
// drive file), then runs the pipeline: start values, robust refinement,
// outlier rejection, final refinement, covariance and status.
// An asynchronous drive (no cycle column) is solved in continuous time
// (lprcal/trajectory.h), as is any drive given with odometry.
Survey solve(const Drive& drive, const Site& site, const SolveOptions& options,
             const ProgressCallback& progress = {});
// With odometry (null: none): its steps enter as residuals between the knots
// of the path and give the start values by dead reckoning.
Survey solve(const Drive& drive, const Site& site, const Odometry* odometry,
             const SolveOptions& options, const ProgressCallback& progress = {});

}  // namespace lprcal
