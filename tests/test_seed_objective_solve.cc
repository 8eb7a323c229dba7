// The paper's objective through the whole pipeline: on multipath-free data it
// lands within the noise of the range objective, and grad F vanishes at the
// point it returns.

#include <gtest/gtest.h>

#include <cmath>
#include <map>

#include "block_system.h"
#include "levenberg_marquardt.h"
#include "lprcal/simulate.h"
#include "lprcal/solve.h"
#include "objectives.h"
#include "problem.h"

namespace lprcal {
namespace {

Simulation multipath_free_seed_site(std::uint64_t seed) {
  SimulationOptions options;
  options.kind = SiteKind::kSeed;
  options.seed = seed;
  options.multipath_fraction = 0.0;
  options.gross_outlier_probability = 0.0;
  return simulate(options);
}

TEST(SeedObjectiveSolve, LandsWithinTheNoiseOfTheRangeObjective) {
  for (std::uint64_t seed : {1u, 2u, 3u}) {
    const Simulation simulation = multipath_free_seed_site(seed);
    SolveOptions range_options;
    SolveOptions seed_options;
    seed_options.objective = Objective::kSeed;
    const Survey by_range = solve(simulation.drive, simulation.site, range_options);
    const Survey by_seed = solve(simulation.drive, simulation.site, seed_options);
    ASSERT_TRUE(by_range.summary.usable()) << by_range.summary.one_line();
    ASSERT_TRUE(by_seed.summary.usable()) << by_seed.summary.one_line();
    ASSERT_EQ(by_range.transponders.size(), by_seed.transponders.size());
    for (std::size_t i = 0; i < by_range.transponders.size(); ++i) {
      const TransponderResult& a = by_range.transponders[i];
      const TransponderResult& b = by_seed.transponders[i];
      ASSERT_EQ(a.id, b.id);
      if (a.status == TransponderStatus::kKnown) {
        continue;
      }
      // Both estimate the same point from the same ranges with nearly the same
      // weights (w = 10 / r^2 on squared ranges is uniform weight on ranges),
      // so they differ by a fraction of the noise, far less than its sigma.
      const double difference = std::hypot(a.x_m - b.x_m, a.y_m - b.y_m);
      const double sigma = std::hypot(a.sigma_x_m, a.sigma_y_m);
      EXPECT_LT(difference, sigma) << "transponder " << a.id << " seed " << seed;
    }
  }
}

TEST(SeedObjectiveSolve, GradientVanishesAtTheReturnedPoint) {
  const Simulation simulation = multipath_free_seed_site(4);
  SolveOptions options;
  options.objective = Objective::kSeed;
  const Survey survey = solve(simulation.drive, simulation.site, options);
  ASSERT_TRUE(survey.summary.usable()) << survey.summary.one_line();

  // Rebuild F at the returned transponders and trajectory.
  const internal::Problem problem = internal::build_problem(simulation.drive, simulation.site);
  internal::State state;
  state.resize(problem);
  std::map<int, const TransponderResult*> rows;
  for (const TransponderResult& row : survey.transponders) {
    rows[row.id] = &row;
  }
  for (int t = 0; t < problem.num_transponders(); ++t) {
    const TransponderResult& row = *rows.at(problem.transponder_ids[t]);
    ASSERT_TRUE(std::isfinite(row.x_m));
    state.transponder[t] = internal::Vec2(row.x_m, row.y_m);
    state.transponder_active[t] = 1;
  }
  std::map<std::int64_t, const PositionResult*> positions;
  for (const PositionResult& p : survey.trajectory) {
    positions[p.cycle] = &p;
  }
  for (int k = 0; k < problem.num_cycles(); ++k) {
    const PositionResult& p = *positions.at(problem.cycle_ids[k]);
    if (p.located) {
      state.position[k] = internal::Vec2(p.x_m, p.y_m);
      state.position_active[k] = 1;
    }
  }
  // The ranges the survey used, which F was minimised over: its per-range
  // results say which (the residual test's and the series filter's
  // rejections both left out).
  ASSERT_EQ(survey.ranges.size(), simulation.drive.ranges.size());
  std::vector<char> used(problem.num_obs(), 0);
  for (int o = 0; o < problem.num_obs(); ++o) {
    used[o] =
        survey.ranges[static_cast<std::size_t>(problem.obs[o].drive_index)].use == RangeUse::kUsed
            ? 1
            : 0;
  }
  const internal::ActiveSet active =
      internal::ActiveSet::from_state(problem, state, used, /*fix_known=*/false);
  const internal::SeedObjective objective(problem, options.seed_gamma);
  internal::BlockSystem at_solution;
  objective.linearize(state, active, &at_solution);

  // Scale: the gradient a 1 cm displacement of every position would cause.
  internal::State moved = state;
  for (int k = 0; k < problem.num_cycles(); ++k) {
    if (moved.position_active[k] != 0) {
      moved.position[k].x() += 0.01;
    }
  }
  internal::BlockSystem displaced;
  objective.linearize(moved, active, &displaced);
  const double reference = internal::max_abs_gradient(displaced, active);
  ASSERT_GT(reference, 0.0);
  // The table rounds coordinates to 0.1 mm, which leaves a small gradient; a
  // stationary point of F moves by no more than that rounding when Newton's
  // method is run on from it, and there the gradient vanishes.
  internal::SchurSolver solver(problem, active, LinearSolverType::kDense, 600, 1);
  internal::LmOptions lm;
  lm.function_tolerance = 1e-15;
  lm.parameter_tolerance = 1e-14;
  internal::State polished = state;
  const internal::LmResult result =
      internal::levenberg_marquardt(problem, active, objective, solver, lm, &polished);
  EXPECT_NE(result.termination, TerminationType::kFailure) << result.message;
  double moved_most = 0.0;
  for (int t = 0; t < problem.num_transponders(); ++t) {
    moved_most = std::max(moved_most, (polished.transponder[t] - state.transponder[t]).norm());
  }
  EXPECT_LT(moved_most, 1e-3) << "a transponder moved " << moved_most << " m on from the result";
  internal::BlockSystem at_minimum;
  objective.linearize(polished, active, &at_minimum);
  EXPECT_LT(internal::max_abs_gradient(at_minimum, active), 1e-3 * reference);
  EXPECT_GT(internal::max_abs_gradient(at_solution, active), 0.0);
}

}  // namespace
}  // namespace lprcal
