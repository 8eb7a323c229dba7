#pragma once
// The one-sided residual test per cycle: reflections only lengthen a range.
// A cycle that ranges a reflection among few others can settle where the
// reflected range fits and a clean one does not; the symmetric residual test
// then rejects the clean range and keeps the reflection. Each located cycle
// is placed again by the subsets of its ranges that leave out one or two, and
// moved to the placement that explains its ranges best under the one-sided
// model (docs/solver.md, "The one-sided reflection test").

#include <vector>

#include "problem.h"

namespace lprcal::internal {

// Score of a residual e = measured - predicted, in units of a chi-square half:
// e^2 / (2 sigma^2) for a range the noise explains, capped at the cost of a
// reflection for a long one and at the larger cost of a gross error for a
// short one (no reflection shortens a range).
double one_sided_score(double residual_m, double sigma_m, double long_sigmas, double short_sigmas);

struct ReflectionTestOptions {
  double sigma_m = 0.03;      // the range sigma (the caller's robust estimate if larger)
  double long_sigmas = 4.0;   // a longer range is a reflection (the residual test's limit)
  double short_sigmas = 6.0;  // a shorter one is a gross error, rarer: a higher cap
  double min_gain = 2.0;      // score a new placement must gain to be taken
  // A cycle is tested only if a range of it is not used or is off by more.
  double suspect_sigmas = 2.0;
  // Threads the cycles are split over (each cycle is tested on its own); 0: every core.
  int threads = 1;
};

// Moves each located cycle whose ranges a subset placement explains better
// (under the one-sided score, by more than min_gain) and sets `allowed` of
// that cycle to the ranges the new placement explains. The transponders stay
// where `state` has them; the multipath ranges of the series filter never
// enter. With `only`, the cycles k with (*only)[k] == 0 are left untested.
// Returns the number of cycles moved.
int place_cycles_one_sided(const Problem& problem, const ReflectionTestOptions& options,
                           std::vector<char>* allowed, State* state,
                           const std::vector<char>* only = nullptr);

// The cycles whose test could come out otherwise than last time: those whose
// placement or used ranges changed from `before` to `after`, or one of whose
// transponders moved, by more than `tolerance_m`; and the three located
// neighbours each side of each, whose prediction of it the test compares.
std::vector<char> cycles_to_test_again(const Problem& problem, const State& before,
                                       const std::vector<char>& allowed_before, const State& after,
                                       const std::vector<char>& allowed_after, double tolerance_m);

}  // namespace lprcal::internal
