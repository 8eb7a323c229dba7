// The unexplained-cycle test (solver/src/unexplained_cycles.h): the chance a
// right reconstruction leaves a cycle unexplained, the bias rate estimated
// from the explained cycles, and on the true geometry of every simulated kind
// with the default and the real-world effects, the share the truth leaves
// against the fixed limit.

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <random>

#include "lprcal/simulate.h"
#include "problem.h"
#include "support/test_support.h"
#include "unexplained_cycles.h"

namespace lprcal {
namespace {

TEST(UnexplainedCycles, ChanceFollowsTheBinomialTail) {
  // Three ranges: explained only if all three agree.
  EXPECT_NEAR(internal::chance_unexplained(3, 0.1), 1.0 - std::pow(0.9, 3), 1e-12);
  // Four: three of four must agree, so two or more biased.
  const double four = 1.0 - std::pow(0.9, 4) - 4.0 * 0.1 * std::pow(0.9, 3);
  EXPECT_NEAR(internal::chance_unexplained(4, 0.1), four, 1e-12);
  // Eight: four of eight must agree, so five or more biased.
  double eight = 0.0;
  const double choose[] = {56.0, 28.0, 8.0, 1.0};  // C(8, 5..8)
  for (int b = 5; b <= 8; ++b) {
    eight += choose[b - 5] * std::pow(0.1, b) * std::pow(0.9, 8 - b);
  }
  EXPECT_NEAR(internal::chance_unexplained(8, 0.1), eight, 1e-12);
  EXPECT_DOUBLE_EQ(internal::chance_unexplained(2, 0.0), 1.0);
  EXPECT_DOUBLE_EQ(internal::chance_unexplained(5, 0.0), 0.0);
  EXPECT_NEAR(internal::chance_share({3, 4}, 0.1),
              0.5 * (internal::chance_unexplained(3, 0.1) + four), 1e-12);
}

// Cycles drawn with independent biased ranges: the explained ones alone give
// back the rate, where their plain share of disagreeing ranges is too low.
TEST(UnexplainedCycles, BiasRateFromTheExplainedCyclesIsRecovered) {
  std::mt19937 random(7);
  std::bernoulli_distribution biased(0.12);
  std::uniform_int_distribution<int> size(3, 9);
  std::vector<int> explained_sizes;
  long long disagreeing = 0;
  long long explained_ranges = 0;
  for (int k = 0; k < 20000; ++k) {
    const int n = size(random);
    int bad = 0;
    for (int i = 0; i < n; ++i) {
      bad += biased(random) ? 1 : 0;
    }
    const int agreeing = n - bad;
    if (agreeing >= 3 && 2 * agreeing >= n) {
      explained_sizes.push_back(n);
      disagreeing += bad;
      explained_ranges += n;
    }
  }
  const double plain = static_cast<double>(disagreeing) / static_cast<double>(explained_ranges);
  const double rate = internal::bias_rate_of_explained(explained_sizes, disagreeing);
  EXPECT_LT(plain, 0.11);
  EXPECT_NEAR(rate, 0.12, 0.004);
}

TEST(UnexplainedCycles, RefusedAboveTheFixedShare) {
  internal::UnexplainedCycles cycles;
  cycles.eligible = 1000;
  cycles.unexplained = 15;
  EXPECT_FALSE(cycles.refused());
  cycles.unexplained = 16;
  EXPECT_TRUE(cycles.refused());
  EXPECT_FALSE(internal::UnexplainedCycles{}.refused());  // no eligible cycle
}

struct TruthCase {
  SiteKind kind;
  const char* effects;
  int seed;
};

// The truth, with the ranges corrected by the simulated offset and scale as
// a converged calibration corrects them.
internal::UnexplainedCycles truth_count(const TruthCase& c) {
  SimulationOptions options;
  options.kind = c.kind;
  options.seed = static_cast<std::uint64_t>(c.seed);
  EXPECT_TRUE(apply_effects(c.effects, &options));
  // Polled ranges see the antenna at several instants of a cycle: the truth
  // at the cycle's stamp is no position a per-cycle model fits, so the drive
  // is taken unpolled (as the Cramer-Rao bound takes it); the multipath,
  // outliers, offset and scale stay.
  options.poll_share = 0.0;
  const Simulation simulation = simulate(options);
  internal::Problem problem = internal::build_problem(simulation.drive, simulation.site);
  const internal::State truth = testing::true_state(problem, simulation);
  for (internal::Observation& o : problem.obs) {
    o.range_m = (o.range_m - options.range_offset_m) / options.range_scale;
  }
  return internal::count_unexplained_cycles(problem, truth, simulation.site.range_sigma_m);
}

// The truth passes the fixed limit on every kind but one: the straight
// track with every real-world effect, seed 4, leaves 1.70 % unexplained
// (its solves all stop earlier, at the start values). The bias rate the
// explained cycles give is the simulated one, about 5 % of the ranges by
// default and 10.5 % with the real-world effects.
TEST(UnexplainedCycles, TheTruthPassesAndItsBiasRateIsTheSimulatedOne) {
  const SiteKind kinds[] = {SiteKind::kHall, SiteKind::kLoop, SiteKind::kSeed, SiteKind::kStraight};
  for (SiteKind kind : kinds) {
    for (const char* effects : {"default", "real"}) {
      const bool real = std::strcmp(effects, "real") == 0;
      for (int seed = 1; seed <= 5; ++seed) {
        const internal::UnexplainedCycles u = truth_count({kind, effects, seed});
        const double rate =
            internal::bias_rate_of_explained(u.explained_sizes, u.explained_disagreeing);
        const double chance = internal::chance_share(u.eligible_sizes, rate);
        std::printf(
            "[figures] truth %s %s seed %d: %.2f %% of %d cycles unexplained; bias rate "
            "%.2f %% (explained cycles), chance %.2f %%\n",
            to_string(kind), effects, seed, 100.0 * u.share(), u.eligible, 100.0 * rate,
            100.0 * chance);
        EXPECT_NEAR(rate, real ? 0.105 : 0.05, 0.01) << to_string(kind) << " seed " << seed;
        if (!(kind == SiteKind::kStraight && real && seed == 4)) {
          EXPECT_FALSE(u.refused()) << to_string(kind) << " " << effects << " seed " << seed;
        } else {
          EXPECT_TRUE(u.refused()) << "the known exception passes now: update docs/solver.md";
        }
      }
    }
  }
}

}  // namespace
}  // namespace lprcal
