// The start values' growth on a site too large to refine whole between rounds.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <map>
#include <vector>

#include "lprcal/simulate.h"
#include "problem.h"
#include "start_values.h"

namespace lprcal::internal {
namespace {

// On the port the growth adds a few transponders at the front each round, so
// its refinements between rounds take a window (what the round changed), not
// the whole located drive; the start they build must still be right: every
// transponder located, none far from the truth once aligned to the known
// coordinates. A window that left the front's transponders held, or freed
// them without their ranges, would place them off or not at all.
TEST(StartValueGrowth, ThePortGrowsByWindowsAndEveryTransponderIsNearTheTruth) {
  SimulationOptions options;
  options.kind = SiteKind::kPort;
  options.seed = 1;
  options.cycles = 20000;
  const Simulation simulation = simulate(options);
  const Problem problem = build_problem(simulation.drive, simulation.site);
  const std::vector<char> allowed(problem.num_obs(), 1);
  StartOptions start_options;
  start_options.threads = 2;
  State state;
  const StartResult start = compute_start_values(problem, allowed, start_options, &state);
  ASSERT_TRUE(start.ok) << start.message;
  EXPECT_GT(start.windowed_growth_refinements, 0);
  EXPECT_GT(start.whole_growth_refinements, 0) << "the early rounds refine everything";
  EXPECT_EQ(start.transponders_located, problem.num_transponders());
  EXPECT_LT(start.alignment.rms_m, 0.1);
  std::map<long long, Vec2> truth;
  for (const TruePosition& t : simulation.truth) {
    truth[t.key] = Vec2(t.x_m, t.y_m);
  }
  double worst = 0.0;
  for (int t = 0; t < problem.num_transponders(); ++t) {
    worst = std::max(worst, (state.transponder[t] - truth.at(problem.transponder_ids[t])).norm());
  }
  EXPECT_LT(worst, 0.1) << "worst start-value error of a transponder";
  RecordProperty("worst_error_m", std::to_string(worst));
  std::printf(
      "[figures] port start: %d windowed and %d whole growth refinements, worst %.3f m, "
      "alignment rms %.3f m\n",
      start.windowed_growth_refinements, start.whole_growth_refinements, worst,
      start.alignment.rms_m);
}

}  // namespace
}  // namespace lprcal::internal
