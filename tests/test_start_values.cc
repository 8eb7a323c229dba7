// The start values: the growth on a site too large to refine whole between
// rounds, and the start on a thinned drive for long ones.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <map>
#include <vector>

#include "key_counter.h"
#include "lprcal/io.h"
#include "lprcal/simulate.h"
#include "multilateration.h"
#include "problem.h"
#include "range_series.h"
#include "start_values.h"
#include "support/small_problem.h"
#include "support/test_support.h"

namespace lprcal::internal {
namespace {

// On the port the growth adds a few transponders at the front each round, so
// its refinements between rounds take a window (what the round changed), not
// the whole located drive; the start they build must still be right: every
// transponder located, none far from the truth once aligned to the known
// coordinates. A window that left the front's transponders held, or freed
// them without their ranges, would place them off or not at all.
// The port's route in 20 000 cycles (seed 1): five stretches of placing.
Simulation port_route() {
  SimulationOptions options;
  options.kind = SiteKind::kPort;
  options.seed = 1;
  options.cycles = 20000;
  return simulate(options);
}

// The port route built into its problem, every range allowed.
struct PortRoute {
  Simulation simulation = port_route();
  Problem problem = build_problem(simulation.drive, simulation.site);
  std::vector<char> allowed = std::vector<char>(static_cast<std::size_t>(problem.num_obs()), 1);
};

std::map<long long, Vec2> by_key(const std::vector<TruePosition>& truth) {
  std::map<long long, Vec2> points;
  for (const TruePosition& t : truth) {
    points[t.key] = Vec2(t.x_m, t.y_m);
  }
  return points;
}

// The largest distance of a start value from the simulated truth.
double worst_start_error(const Simulation& simulation, const Problem& problem, const State& state) {
  const std::map<long long, Vec2> truth = by_key(simulation.truth);
  double worst = 0.0;
  for (int t = 0; t < problem.num_transponders(); ++t) {
    worst = std::max(worst, (state.transponder[t] - truth.at(problem.transponder_ids[t])).norm());
  }
  return worst;
}

TEST(StartValueGrowth, ThePortGrowsByWindowsAndEveryTransponderIsNearTheTruth) {
  const PortRoute route;
  const Simulation& simulation = route.simulation;
  const Problem& problem = route.problem;
  const std::vector<char>& allowed = route.allowed;
  StartOptions start_options;
  start_options.threads = 2;
  State state;
  const StartResult start = compute_start_values(problem, allowed, start_options, &state);
  ASSERT_TRUE(start.ok) << start.message;
  EXPECT_GT(start.windowed_growth_refinements, 0);
  EXPECT_GT(start.whole_growth_refinements, 0) << "the early rounds refine everything";
  EXPECT_EQ(start.transponders_located, problem.num_transponders());
  EXPECT_LT(start.alignment.rms_m, 0.1);
  const double worst = worst_start_error(simulation, problem, state);
  EXPECT_LT(worst, 0.1) << "worst start-value error of a transponder";
  RecordProperty("worst_error_m", std::to_string(worst));
  std::printf(
      "[figures] port start: %d windowed and %d whole growth refinements, worst %.3f m, "
      "alignment rms %.3f m\n",
      start.windowed_growth_refinements, start.whole_growth_refinements, worst,
      start.alignment.rms_m);
}

// The polish locates its transponders on the cores, each from positions
// the loop does not move: the start on one thread and on three differs only
// by the order of the refinements' sums, nowhere by a placement.
TEST(StartValueGrowth, TheStartIsTheSameOnOneThreadAsOnThree) {
  const PortRoute route;
  const Problem& problem = route.problem;
  State one;
  State three;
  for (const auto& [threads, state] : {std::pair{1, &one}, std::pair{3, &three}}) {
    StartOptions options;
    options.threads = threads;
    const StartResult start = compute_start_values(problem, route.allowed, options, state);
    ASSERT_TRUE(start.ok) << threads << " threads: " << start.message;
  }
  EXPECT_EQ(one.transponder_active, three.transponder_active);
  EXPECT_EQ(one.position_active, three.position_active);
  double worst = 0.0;
  for (int t = 0; t < problem.num_transponders(); ++t) {
    if (one.transponder_active[t] != 0) {
      worst = std::max(worst, (one.transponder[t] - three.transponder[t]).norm());
    }
  }
  EXPECT_LT(worst, 1e-6) << "largest difference of a transponder between the thread counts";
}

// Loop drives whose first start attempt went wrong, each for a reason of the
// growth that settles the transponders' sides:
// - Seeds 4 and 5 (default effects) drive stretches where a cycle sees no
//   settled transponder at all: its position is fitted to the undecided ones
//   and the track, and a run of such positions voted two transponders onto
//   their mirror images in unison, which spread to 8 more (17-217 m off) until
//   the first attempt was refused (2 and 3 start attempts). A side now needs
//   votes from anchored positions too.
// - In seed 12 such votes are all there is early on, and right: held back for
//   good, the growth took a wrong turn, so a stalled growth settles them anyway.
// - Seed 11's east road sees only transponders placed, undecided, from the
//   roads before and after it, and no pass along it was ever located: 6 of
//   them were left 28-136 m off and every attempt was refused. A stalled
//   growth now settles such sides jointly, on the cycles it could not reach.
class FirstAttemptStart : public ::testing::TestWithParam<unsigned> {};

TEST_P(FirstAttemptStart, PlacesEveryTransponderNearTheTruth) {
  SimulationOptions simulation_options;
  simulation_options.kind = SiteKind::kLoop;
  simulation_options.seed = GetParam();
  const Simulation simulation = simulate(simulation_options);
  // As solve() starts it: the ranges the series filter took for multipath left out.
  RangeSeriesOptions series_options;
  series_options.range_sigma_m = simulation.site.range_sigma_m;
  const RangeSeries series = filter_range_series(simulation.drive, series_options);
  Drive aligned = simulation.drive;
  for (std::size_t i = 0; i < aligned.ranges.size(); ++i) {
    aligned.ranges[i].range_m = series.aligned_range_m[i];
  }
  const Problem problem = build_problem(aligned, simulation.site);
  std::vector<char> allowed(static_cast<std::size_t>(problem.num_obs()), 1);
  for (int o = 0; o < problem.num_obs(); ++o) {
    allowed[o] =
        series.multipath[static_cast<std::size_t>(problem.obs[o].drive_index)] != 0 ? 0 : 1;
  }
  StartOptions options;
  options.range_sigma_m = simulation.site.range_sigma_m;
  options.attempt = 0;
  State state;
  const StartResult start = compute_start_values(problem, allowed, options, &state);
  ASSERT_TRUE(start.ok) << start.message;
  ASSERT_EQ(start.transponders_located, problem.num_transponders());
  const double worst = worst_start_error(simulation, problem, state);
  EXPECT_LT(worst, 1.0) << "worst start-value error of a transponder, loop seed " << GetParam();
}

INSTANTIATE_TEST_SUITE_P(LoopSeeds, FirstAttemptStart, ::testing::Values(4U, 5U, 11U, 12U));

TEST(StartCycleStride, ThinsOnlyDrivesLongerThanTwiceTheTarget) {
  EXPECT_EQ(start_cycle_stride(20000, 604, 20000), 1) << "the port route in 20 000 cycles";
  EXPECT_EQ(start_cycle_stride(39999, 30, 20000), 1);
  EXPECT_EQ(start_cycle_stride(40000, 30, 20000), 2);
  EXPECT_EQ(start_cycle_stride(200000, 604, 20000), 10) << "the port";
  // 33 cycles per transponder: the terminal keeps 71 429 of its 10^6.
  EXPECT_EQ(start_cycle_stride(1000000, 2072, 20000), 14) << "the terminal";
  EXPECT_EQ(start_cycle_stride(1000000, 2072, 0), 1) << "0: never thin";
}

Simulation hall_seed_one() {
  SimulationOptions options;
  options.kind = SiteKind::kHall;
  options.seed = 1;
  return simulate(options);
}

// A start on one cycle in three of the hall drive, the rest placed from the
// transponders: every transponder and (nearly) every cycle the whole start
// locates is located, and none far from the truth. A placement that took the
// wrong neighbour, or the thinned drive's cycles copied to the wrong places,
// would put cycles metres off.
TEST(ThinnedStart, TheHallStartedOnEveryThirdCycleLocatesTheWholeDrive) {
  const Simulation simulation = hall_seed_one();
  const Problem problem = build_problem(simulation.drive, simulation.site);
  const std::vector<char> allowed(problem.num_obs(), 1);
  StartOptions whole_options;
  whole_options.range_sigma_m = simulation.site.range_sigma_m;
  whole_options.max_start_cycles = 0;
  State whole_state;
  const StartResult whole = compute_start_values(problem, allowed, whole_options, &whole_state);
  ASSERT_TRUE(whole.ok) << whole.message;
  EXPECT_EQ(whole.start_stride, 1);

  StartOptions thinned_options = whole_options;
  thinned_options.max_start_cycles = 1000;  // 3 970 cycles, 22 transponders: stride 3
  State state;
  const StartResult thinned = compute_start_values(problem, allowed, thinned_options, &state);
  ASSERT_TRUE(thinned.ok) << thinned.message;
  EXPECT_EQ(thinned.start_stride, 3);
  EXPECT_EQ(thinned.transponders_located, whole.transponders_located);
  EXPECT_GE(thinned.cycles_located, whole.cycles_located - problem.num_cycles() / 100);
  EXPECT_GT(thinned.placed_cycles, problem.num_cycles() / 2) << "two in three are placed";
  EXPECT_LT(thinned.alignment.rms_m, 0.1);

  const std::map<long long, Vec2> transponder_truth = by_key(simulation.truth);
  double worst_transponder = 0.0;
  for (int t = 0; t < problem.num_transponders(); ++t) {
    if (state.transponder_active[t] != 0) {
      worst_transponder = std::max(
          worst_transponder,
          (state.transponder[t] - transponder_truth.at(problem.transponder_ids[t])).norm());
    }
  }
  EXPECT_LT(worst_transponder, 0.1);
  const std::map<long long, Vec2> trajectory = by_key(simulation.truth_trajectory);
  std::vector<double> position_errors;
  for (int k = 0; k < problem.num_cycles(); ++k) {
    if (state.position_active[k] != 0) {
      position_errors.push_back((state.position[k] - trajectory.at(problem.cycle_ids[k])).norm());
    }
  }
  std::sort(position_errors.begin(), position_errors.end());
  ASSERT_FALSE(position_errors.empty());
  int whole_far = 0;
  for (int k = 0; k < problem.num_cycles(); ++k) {
    if (whole_state.position_active[k] != 0) {
      whole_far += (whole_state.position[k] - trajectory.at(problem.cycle_ids[k])).norm() > 1.0;
    }
  }
  const int far = static_cast<int>(std::count_if(position_errors.begin(), position_errors.end(),
                                                 [](double e) { return e > 1.0; }));
  // The whole start leaves one cycle more than a metre off here; the
  // screening places such cycles again by consensus.
  EXPECT_LE(far, std::max(4 * whole_far, problem.num_cycles() / 400))
      << "cycles more than a metre off; the whole start has " << whole_far;
  const double p99 = position_errors[position_errors.size() * 99 / 100];
  EXPECT_LT(p99, 0.3) << "99th percentile of the positions' start error";
  std::printf(
      "[figures] hall start on every third cycle: %d of %d cycles located (whole start %d), "
      "%d placed after it; worst transponder %.3f m, positions p99 %.3f m, %d more than 1 m off "
      "(whole start %d)\n",
      thinned.cycles_located, problem.num_cycles(), whole.cycles_located, thinned.placed_cycles,
      worst_transponder, p99, far, whole_far);
}

// The cycles between a thinned start's are placed in stretches of the drive
// on several threads: the placements are the same on one thread as on two or
// three, every stretch's cycles are placed (the port's 20 000 cycles are five
// stretches), and near the truth. A stretch that read a placement another
// thread was writing, or skipped its first or last cycles, would differ or
// leave cycles unplaced.
TEST(ThinnedStart, ThePlacedCyclesDoNotDependOnTheThreads) {
  const PortRoute route;
  const Simulation& simulation = route.simulation;
  const Problem& problem = route.problem;
  const std::vector<char>& allowed = route.allowed;
  const double sigma = simulation.site.range_sigma_m;
  State thinned = testing::true_state(problem, simulation);
  int cleared = 0;
  for (int k = 0; k < problem.num_cycles(); ++k) {
    if (k % 3 != 0) {
      thinned.position_active[k] = 0;
      thinned.position[k] = Vec2::Zero();
      ++cleared;
    }
  }
  State one = thinned;
  const int placed = locate_missing_positions(problem, allowed, sigma, &one, true, 1);
  EXPECT_GT(placed, cleared * 9 / 10);
  for (int threads : {2, 3}) {
    State several = thinned;
    EXPECT_EQ(locate_missing_positions(problem, allowed, sigma, &several, true, threads), placed)
        << threads << " threads";
    EXPECT_EQ(several.position_active, one.position_active) << threads << " threads";
    int differing = 0;
    for (int k = 0; k < problem.num_cycles(); ++k) {
      differing += several.position[k] != one.position[k] ? 1 : 0;
    }
    EXPECT_EQ(differing, 0) << threads << " threads";
  }
  const std::map<long long, Vec2> trajectory = by_key(simulation.truth_trajectory);
  std::vector<double> errors;
  int unplaced_per_stretch[5] = {0, 0, 0, 0, 0};
  for (int k = 0; k < problem.num_cycles(); ++k) {
    if (k % 3 == 0) {
      continue;
    }
    if (one.position_active[k] == 0) {
      ++unplaced_per_stretch[std::min(4, k / 4096)];
      continue;
    }
    errors.push_back((one.position[k] - trajectory.at(problem.cycle_ids[k])).norm());
  }
  for (int stretch = 0; stretch < 5; ++stretch) {
    EXPECT_LT(unplaced_per_stretch[stretch], 4096 / 10) << "stretch " << stretch;
  }
  ASSERT_FALSE(errors.empty());
  std::sort(errors.begin(), errors.end());
  EXPECT_LT(errors[errors.size() * 99 / 100], 0.3) << "99th percentile of the placed cycles' error";
}

// A cycle between a thinned start's with one reflected range among five or
// more agrees with its neighbours' line but for that range, and is placed
// from the line without a multilateration: the robust fit from the line
// must still put it where its clean ranges do (a least-squares fit would
// follow the 1.5 m reflection by decimetres).
TEST(ThinnedStart, ACycleWithOneReflectedRangeIsPlacedWhereItsCleanRangesAre) {
  PortRoute route;
  const Simulation& simulation = route.simulation;
  Problem& problem = route.problem;
  const std::vector<char>& allowed = route.allowed;
  const double sigma = simulation.site.range_sigma_m;
  State thinned = testing::true_state(problem, simulation);
  std::vector<char> reflected(problem.num_cycles(), 0);
  for (int k = 0; k < problem.num_cycles(); ++k) {
    if (k % 3 == 0) {
      continue;
    }
    thinned.position_active[k] = 0;
    thinned.position[k] = Vec2::Zero();
    if (problem.cycle_begin[k + 1] - problem.cycle_begin[k] >= 5) {
      problem.obs[problem.cycle_begin[k] + k % 5].range_m += 1.5;
      reflected[k] = 1;
    }
  }
  locate_missing_positions(problem, allowed, sigma, &thinned, true, 2);
  const std::map<long long, Vec2> trajectory = by_key(simulation.truth_trajectory);
  std::vector<double> errors;
  int unplaced = 0;
  for (int k = 0; k < problem.num_cycles(); ++k) {
    if (reflected[k] == 0) {
      continue;
    }
    if (thinned.position_active[k] == 0) {
      ++unplaced;
      continue;
    }
    errors.push_back((thinned.position[k] - trajectory.at(problem.cycle_ids[k])).norm());
  }
  ASSERT_GT(errors.size(), 1000u);
  EXPECT_LT(unplaced, static_cast<int>(errors.size()) / 100);
  std::sort(errors.begin(), errors.end());
  EXPECT_LT(errors[errors.size() / 2], 2.0 * sigma) << "median error of the reflected cycles";
  EXPECT_LT(errors[errors.size() * 99 / 100], 0.15) << "99th percentile";
}

// The mirror test flips a transponder put at its mirror image back, and the
// same ones on one thread as on two: each transponder is re-fitted alone.
TEST(MirrorTest, FlipsAMirroredTransponderBackOnAnyNumberOfThreads) {
  const Simulation simulation = hall_seed_one();
  const Problem problem = build_problem(simulation.drive, simulation.site);
  const std::vector<char> allowed(problem.num_obs(), 1);
  const State truth = testing::true_state(problem, simulation);
  State mirrored = truth;
  int free_transponders = 0;
  for (int t = 0; t < problem.num_transponders(); ++t) {
    if (problem.fixed[t][0] || problem.fixed[t][1]) {
      continue;
    }
    ++free_transponders;
    if (free_transponders % 4 == 1) {
      // Its mirror image about the line of the positions that see it.
      std::vector<Anchor> anchors;
      for (int o = 0; o < problem.num_obs(); ++o) {
        if (problem.obs[o].transponder == t) {
          anchors.push_back(Anchor{truth.position[problem.obs_cycle[o]], 0.0, 0.0});
        }
      }
      mirrored.transponder[t] = mirror(principal_line(anchors), truth.transponder[t]);
    }
  }
  const int expected = (free_transponders + 3) / 4;
  const double scale = 3.0 * simulation.site.range_sigma_m;
  State one = mirrored;
  EXPECT_EQ(flip_mirrored_transponders(problem, allowed, scale, &one, 1), expected);
  State two = mirrored;
  EXPECT_EQ(flip_mirrored_transponders(problem, allowed, scale, &two, 2), expected);
  for (int t = 0; t < problem.num_transponders(); ++t) {
    EXPECT_EQ(two.transponder[t], one.transponder[t]) << "transponder " << t;
    EXPECT_LT((one.transponder[t] - truth.transponder[t]).norm(), 0.1) << "transponder " << t;
  }
}

// A transponder left unlocated is found again from the located positions
// that see it, where the start had it; one seen from too few positions stays
// unlocated.
TEST(ThinnedStart, ATransponderTheStartMissedIsLocatedFromThePositions) {
  const Simulation simulation = hall_seed_one();
  const Problem problem = build_problem(simulation.drive, simulation.site);
  std::vector<char> allowed(problem.num_obs(), 1);
  StartOptions start_options;
  start_options.range_sigma_m = simulation.site.range_sigma_m;
  State start;
  ASSERT_TRUE(compute_start_values(problem, allowed, start_options, &start).ok);
  const int missed = 5;
  const int rare = 9;
  ASSERT_NE(start.transponder_active[missed], 0);
  ASSERT_NE(start.transponder_active[rare], 0);
  State state = start;
  for (int t : {missed, rare}) {
    state.transponder_active[t] = 0;
    state.transponder[t] = Vec2::Zero();
  }
  // The rare one keeps five ranges: one short of the growth's six.
  int kept = 0;
  for (int o = 0; o < problem.num_obs(); ++o) {
    if (problem.obs[o].transponder == rare && state.position_active[problem.obs_cycle[o]] != 0) {
      allowed[o] = kept < 5 ? 1 : 0;
      ++kept;
    }
  }
  EXPECT_EQ(
      locate_transponders_from_positions(problem, allowed, start_options.range_sigma_m, &state), 1);
  ASSERT_NE(state.transponder_active[missed], 0);
  EXPECT_LT((state.transponder[missed] - start.transponder[missed]).norm(), 0.05);
  EXPECT_EQ(state.transponder_active[rare], 0);
}

// A cycle that lost most of its ranges is placed again by consensus, on the
// cores from 20 000 cycles on: cycles thrown 30 m off with their ranges
// rejected come back to the truth, the others stay, and one thread and three
// move the same cycles to the same places.
TEST(RelocateMostlyRejectedPositions, MisplacedCyclesComeBackAlikeOnOneThreadAndOnThree) {
  const PortRoute route;
  const Problem& problem = route.problem;
  const State truth = testing::true_state(problem, route.simulation);
  State thrown = truth;
  std::vector<char> allowed = route.allowed;
  std::vector<int> misplaced;
  for (int k = 100; k < problem.num_cycles(); k += 997) {
    if (problem.cycle_begin[k + 1] - problem.cycle_begin[k] < 5) {
      continue;
    }
    misplaced.push_back(k);
    thrown.position[k] += Vec2(30.0, -20.0);
    for (int o = problem.cycle_begin[k]; o < problem.cycle_begin[k + 1]; ++o) {
      allowed[o] = 0;
    }
  }
  ASSERT_GE(misplaced.size(), 15u);
  State one = thrown;
  State three = thrown;
  std::vector<char> one_allowed = allowed;
  std::vector<char> three_allowed = allowed;
  const int moved_one =
      relocate_mostly_rejected_positions(problem, &one_allowed, 0.25, 0.09, &one, 1);
  const int moved_three =
      relocate_mostly_rejected_positions(problem, &three_allowed, 0.25, 0.09, &three, 3);
  EXPECT_EQ(moved_one, static_cast<int>(misplaced.size()));
  EXPECT_EQ(moved_three, moved_one);
  EXPECT_EQ(one.position, three.position);
  EXPECT_EQ(one_allowed, three_allowed);
  // Consensus, not the truth: a cycle whose ranges carry a reflection can
  // settle where more of them agree (one of the 17 here, 5 m off).
  std::size_t back = 0;
  for (int k : misplaced) {
    back += (three.position[k] - truth.position[k]).norm() < 0.2;
    EXPECT_EQ(three_allowed[problem.cycle_begin[k]], 1) << "cycle " << k << "'s ranges allowed";
  }
  EXPECT_GE(10 * back, 9 * misplaced.size()) << back << " of " << misplaced.size() << " back";
  for (int k = 0; k < problem.num_cycles(); ++k) {
    if (std::find(misplaced.begin(), misplaced.end(), k) == misplaced.end()) {
      ASSERT_EQ(three.position[k], truth.position[k]) << "cycle " << k << " moved";
    }
  }
}

// The block candidates' counter against std::map: every key's count, across
// several growths of the table, key 0 and the top bit included.
TEST(KeyCounter, CountsEveryKeyAsAMapWould) {
  KeyCounter counter;
  std::map<std::uint64_t, int> expected;
  test_problems::Rng rng(99);
  for (int i = 0; i < 50000; ++i) {
    // Few distinct keys, many repeats, as the four-transponder subsets are.
    const std::uint64_t key = static_cast<std::uint64_t>(rng.index(16384)) |
                              (static_cast<std::uint64_t>(rng.index(4)) << 48);
    counter.add(key);
    ++expected[key];
  }
  for (std::uint64_t key : {std::uint64_t{0}, std::uint64_t{0}, std::uint64_t{1} << 63}) {
    counter.add(key);
    ++expected[key];
  }
  std::map<std::uint64_t, int> counted;
  counter.for_each([&counted](std::uint64_t key, int count) {
    EXPECT_EQ(counted.count(key), 0u) << key;
    counted[key] = count;
  });
  EXPECT_GT(expected.size(), 10000u);
  EXPECT_EQ(counted, expected);
}

// A start grown on ranges 0.3 % long is 0.3 % too large. Where the site
// estimates a range scale and gives five known values, the alignment is a
// similarity: the start comes back onto the known coordinates whole, where
// the best rigid motion misfits them (the loop with every effect: 0.48 m,
// refused as a wrong start). Four values leave nothing over for a scale, and
// a scale beyond what any unit has is not taken.
State scaled_and_turned(const State& truth, double scale) {
  State moved = truth;
  const double c = std::cos(0.7);
  const double s = std::sin(0.7);
  auto move = [&](Vec2* v) {
    *v = scale * Vec2(c * v->x() - s * v->y(), s * v->x() + c * v->y()) + Vec2(-40.0, 25.0);
  };
  for (Vec2& t : moved.transponder) {
    move(&t);
  }
  for (Vec2& b : moved.position) {
    move(&b);
  }
  return moved;
}

TEST(AlignToKnownCoordinates, AScaledStartIsAlignedByASimilarityWhereTheSiteEstimatesAScale) {
  SimulationOptions options;
  options.kind = SiteKind::kSeed;
  options.seed = 1;
  ASSERT_TRUE(apply_effects("real", &options));
  Simulation simulation = simulate(options);
  const Problem problem = build_problem(simulation.drive, simulation.site);
  const State truth = testing::true_state(problem, simulation);

  State similar = scaled_and_turned(truth, 1.003);
  const Alignment alignment = align_to_known_coordinates(problem, &similar, true);
  EXPECT_TRUE(alignment.scaled);
  EXPECT_NEAR(alignment.scale, 1.0 / 1.003, 1e-9);
  EXPECT_LT(alignment.rms_m, 1e-6);
  EXPECT_GT(alignment.other_mirror_rms_m, 1.0);
  double worst = 0.0;
  for (int t = 0; t < problem.num_transponders(); ++t) {
    worst = std::max(worst, (similar.transponder[t] - truth.transponder[t]).norm());
  }
  EXPECT_LT(worst, 1e-6);

  State rigid = scaled_and_turned(truth, 1.003);
  const Alignment rigid_alignment = align_to_known_coordinates(problem, &rigid, false);
  EXPECT_FALSE(rigid_alignment.scaled);
  EXPECT_GT(rigid_alignment.rms_m, 0.05);

  State too_far = scaled_and_turned(truth, 1.05);
  const Alignment clamped = align_to_known_coordinates(problem, &too_far, true);
  EXPECT_NEAR(clamped.scale, 1.0 - kMaxStartRangeScaleError, 1e-12);
  EXPECT_GT(clamped.rms_m, 1.0);

  // Four known values: the x of the last fully known transponder taken away.
  for (auto it = simulation.site.transponders.rbegin(); it != simulation.site.transponders.rend();
       ++it) {
    if (it->x_m && it->y_m) {
      it->x_m.reset();
      break;
    }
  }
  const Problem four = build_problem(simulation.drive, simulation.site);
  State four_start = scaled_and_turned(testing::true_state(four, simulation), 1.003);
  const Alignment four_alignment = align_to_known_coordinates(four, &four_start, true);
  EXPECT_FALSE(four_alignment.scaled);
  EXPECT_DOUBLE_EQ(four_alignment.scale, 1.0);
}

}  // namespace
}  // namespace lprcal::internal
