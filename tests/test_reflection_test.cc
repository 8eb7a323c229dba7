// The one-sided reflection test per cycle (solver/src/reflection_test.h).

#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include "lprcal/simulate.h"
#include "problem.h"
#include "reflection_test.h"
#include "support/test_support.h"

namespace lprcal {
namespace {

TEST(OneSidedScore, ALongRangeCostsLessThanAShortOneAndNoiseCostsItsSquare) {
  const double sigma = 0.03;
  EXPECT_DOUBLE_EQ(internal::one_sided_score(0.03, sigma, 4.0, 6.0), 0.5);
  EXPECT_DOUBLE_EQ(internal::one_sided_score(-0.03, sigma, 4.0, 6.0), 0.5);
  EXPECT_DOUBLE_EQ(internal::one_sided_score(0.6, sigma, 4.0, 6.0), 8.0);
  EXPECT_DOUBLE_EQ(internal::one_sided_score(-0.6, sigma, 4.0, 6.0), 18.0);
  EXPECT_LT(internal::one_sided_score(2.0, sigma, 4.0, 6.0),
            internal::one_sided_score(-2.0, sigma, 4.0, 6.0));
}

// Least-squares point on the listed ranges of cycle k, from `start`.
internal::Vec2 least_squares_point(const internal::Problem& problem, const internal::State& state,
                                   int k, const std::vector<char>& use, internal::Vec2 start) {
  for (int iteration = 0; iteration < 20; ++iteration) {
    internal::Mat2 normal = internal::Mat2::Zero();
    internal::Vec2 rhs = internal::Vec2::Zero();
    internal::State at = state;
    at.position[k] = start;
    for (int o = problem.cycle_begin[k]; o < problem.cycle_begin[k + 1]; ++o) {
      if (use[o] == 0) {
        continue;
      }
      const double predicted = internal::predicted_range(problem, at, problem.obs[o], k);
      const internal::Vec2 gradient =
          (start - state.transponder[problem.obs[o].transponder]) / predicted;
      normal += gradient * gradient.transpose();
      rhs += gradient * (problem.obs[o].range_m - predicted);
    }
    start += normal.ldlt().solve(rhs);
  }
  return start;
}

// A cycle with a reflection among its ranges, placed where all its ranges
// fit best together (the reflection pulls it off), is placed again without
// the reflection; cycles the noise alone explains stay where they are. The
// neighbours' line is the drive's: it has the say where the ranges tie.
TEST(PlaceCyclesOneSided, TakesTheReflectionOutAndLeavesCleanCyclesAlone) {
  SimulationOptions options;
  options.kind = SiteKind::kHall;
  options.seed = 2;
  ASSERT_TRUE(apply_effects("clean", &options));
  const Simulation simulation = simulate(options);
  internal::Problem problem = internal::build_problem(simulation.drive, simulation.site);
  internal::State state = testing::true_state(problem, simulation);
  const double sigma = simulation.site.range_sigma_m;

  // Each cycle where its ranges put it, as a solve would (the truth lies
  // off that by the noise).
  std::vector<char> all(problem.num_obs(), 1);
  for (int k = 0; k < problem.num_cycles(); ++k) {
    if (problem.cycle_begin[k + 1] - problem.cycle_begin[k] >= 3) {
      state.position[k] = least_squares_point(problem, state, k, all, state.position[k]);
    }
  }
  internal::ReflectionTestOptions reflection;
  reflection.sigma_m = sigma;
  {
    std::vector<char> allowed(problem.num_obs(), 1);
    internal::State at_truth = state;
    const int moved = internal::place_cycles_one_sided(problem, reflection, &allowed, &at_truth);
    EXPECT_LE(moved, problem.num_cycles() / 100)
        << "of " << problem.num_cycles() << " clean cycles";
  }

  // Every tenth cycle with six ranges or more: its first range 0.6 m long.
  std::vector<int> reflected_cycles;
  std::vector<char> allowed(problem.num_obs(), 1);
  std::vector<internal::Vec2> clean_fit(problem.num_cycles());
  for (int k = 0; k < problem.num_cycles(); k += 10) {
    const int first = problem.cycle_begin[k];
    if (problem.cycle_begin[k + 1] - first < 6) {
      continue;
    }
    std::vector<char> use(problem.num_obs(), 0);
    for (int o = first + 1; o < problem.cycle_begin[k + 1]; ++o) {
      use[o] = 1;
    }
    clean_fit[k] = least_squares_point(problem, state, k, use, state.position[k]);
    problem.obs[first].range_m += 0.6;
    use[first] = 1;
    state.position[k] = least_squares_point(problem, state, k, use, state.position[k]);
    reflected_cycles.push_back(k);
  }
  ASSERT_GE(reflected_cycles.size(), 50u);
  // The cycles are tested split over threads: the same placements and ranges on every split.
  for (int threads : {2, 3}) {
    SCOPED_TRACE("threads " + std::to_string(threads));
    internal::ReflectionTestOptions split = reflection;
    split.threads = threads;
    std::vector<char> split_allowed = allowed;
    internal::State split_state = state;
    internal::ReflectionTestOptions serial = reflection;
    serial.threads = 1;
    std::vector<char> serial_allowed = allowed;
    internal::State serial_state = state;
    const int moved =
        internal::place_cycles_one_sided(problem, split, &split_allowed, &split_state);
    EXPECT_EQ(moved,
              internal::place_cycles_one_sided(problem, serial, &serial_allowed, &serial_state));
    EXPECT_GE(moved, static_cast<int>(reflected_cycles.size()) / 2);
    EXPECT_EQ(split_allowed, serial_allowed);
    EXPECT_EQ(split_state.position, serial_state.position);
  }
  // Left out by `only`, a reflected cycle is not tested: it stays where it is.
  {
    std::vector<char> only(static_cast<std::size_t>(problem.num_cycles()), 1);
    for (int k : reflected_cycles) {
      only[k] = 0;
    }
    std::vector<char> only_allowed = allowed;
    internal::State only_state = state;
    internal::place_cycles_one_sided(problem, reflection, &only_allowed, &only_state, &only);
    for (int k : reflected_cycles) {
      EXPECT_EQ(only_state.position[k], state.position[k]) << k;
      EXPECT_NE(only_allowed[problem.cycle_begin[k]], 0) << k;
    }
  }
  internal::place_cycles_one_sided(problem, reflection, &allowed, &state);
  int placed_back = 0;
  for (int k : reflected_cycles) {
    const int first = problem.cycle_begin[k];
    bool clean_allowed = true;
    for (int o = first + 1; o < problem.cycle_begin[k + 1]; ++o) {
      clean_allowed = clean_allowed && allowed[o] != 0;
    }
    placed_back +=
        (state.position[k] - clean_fit[k]).norm() < 1e-4 && allowed[first] == 0 && clean_allowed;
  }
  EXPECT_GE(placed_back, static_cast<int>(0.95 * static_cast<double>(reflected_cycles.size())))
      << "of " << reflected_cycles.size();
}

// After a screening only what it changed is tested again: a cycle moved by
// more than the tolerance, or whose used ranges changed, with its three
// located neighbours each side; every cycle ranging a transponder that moved.
// Moves within the tolerance change nothing.
TEST(CyclesToTestAgain, AreWhatChangedAndTheirNeighbours) {
  SimulationOptions options;
  options.kind = SiteKind::kSeed;
  options.seed = 1;
  const Simulation simulation = simulate(options);
  const internal::Problem problem = internal::build_problem(simulation.drive, simulation.site);
  const internal::State before = testing::true_state(problem, simulation);
  const std::vector<char> allowed_before(problem.num_obs(), 1);
  const double tolerance = 0.003;
  const auto count = [](const std::vector<char>& flags) {
    return static_cast<int>(std::count(flags.begin(), flags.end(), 1));
  };

  internal::State after = before;
  for (internal::Vec2& position : after.position) {
    position += internal::Vec2(0.002, -0.001);  // within the tolerance
  }
  for (internal::Vec2& transponder : after.transponder) {
    transponder += internal::Vec2(-0.001, 0.002);
  }
  EXPECT_EQ(count(internal::cycles_to_test_again(problem, before, allowed_before, after,
                                                 allowed_before, tolerance)),
            0);

  const int moved_cycle = 200;
  after.position[moved_cycle] += internal::Vec2(0.01, 0.0);
  std::vector<char> again = internal::cycles_to_test_again(problem, before, allowed_before, after,
                                                           allowed_before, tolerance);
  EXPECT_EQ(count(again), 7);
  for (int k = moved_cycle - 3; k <= moved_cycle + 3; ++k) {
    EXPECT_EQ(again[k], 1) << k;
  }

  std::vector<char> allowed_after = allowed_before;
  const int rejected_cycle = 400;
  allowed_after[problem.cycle_begin[rejected_cycle]] = 0;
  again = internal::cycles_to_test_again(problem, before, allowed_before, after, allowed_after,
                                         tolerance);
  EXPECT_EQ(count(again), 14);
  EXPECT_EQ(again[rejected_cycle], 1);

  const int moved_transponder = 3;
  after.transponder[moved_transponder] += internal::Vec2(0.0, 0.05);
  again = internal::cycles_to_test_again(problem, before, allowed_before, after, allowed_after,
                                         tolerance);
  for (int o = 0; o < problem.num_obs(); ++o) {
    if (problem.obs[o].transponder == moved_transponder) {
      EXPECT_EQ(again[problem.obs_cycle[o]], 1) << o;
    }
  }
  EXPECT_GT(count(again), 14);
  EXPECT_LT(count(again), problem.num_cycles());
}

}  // namespace
}  // namespace lprcal
