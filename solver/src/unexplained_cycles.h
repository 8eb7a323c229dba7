#pragma once
// Consistency with all the data, not just the ranges kept: a reconstruction
// in a wrong local minimum fits its own ranges (the residual test removed the
// rest) but leaves many cycles that no position explains. A right one leaves
// some too, by chance: a cycle is unexplained when most of its ranges are
// biased (multipath bursts, gross errors).
//
// The limit is a fixed share. A limit derived from the data (the binomial
// chance of a cycle being unexplained at the drive's per-range bias rate,
// chance_unexplained below) was measured against it and separates worse: a
// wrong basin is wrong by a little everywhere, so it raises the bias rate it
// sees, and its chance, with its share (seed site "real" seed 5's wrong scale
// minimum leaves 2.0 % unexplained against a chance of 3.1 %), while right
// reconstructions of a straight track leave up to 4.4 times their chance
// (docs/solver.md, pipeline step 5, "The limit, measured").

#include <vector>

#include "problem.h"

namespace lprcal::internal {

// Right reconstructions measured leave at most 1.49 % of their cycles
// unexplained (loop, every real-world effect, seed 1), the wrong basins at
// least 1.63 % (straight seed 4, bent around one transponder).
constexpr double kMaxUnexplainedShare = 0.015;

struct UnexplainedCycles {
  int eligible = 0;     // cycles with three or more ranges to located transponders
  int unexplained = 0;  // of those, fit neither their position nor a fresh multilateration
  // For the chance a right reconstruction leaves (the measurements of the
  // limit): the number of ranges of each eligible cycle, of each explained
  // one, and the ranges that disagree with the cycle's position.
  std::vector<int> eligible_sizes;
  std::vector<int> explained_sizes;
  long long ranges = 0;
  long long disagreeing = 0;
  long long explained_disagreeing = 0;

  double share() const { return eligible > 0 ? static_cast<double>(unexplained) / eligible : 0.0; }
  bool refused() const { return share() > kMaxUnexplainedShare; }
};

// The cycles' count. `sigma` is the site's range sigma: a range agrees
// within max(4 sigma, 0.1 m); a cycle is explained when at least three of its
// ranges, and most of them, agree.
UnexplainedCycles count_unexplained_cycles(const Problem& problem, const State& state,
                                           double sigma);

// Probability that fewer than max(3, ceil(n / 2)) of n ranges agree, each
// biased independently with probability `bias_rate`: how likely a cycle of a
// right reconstruction is unexplained by chance.
double chance_unexplained(int ranges, double bias_rate);

// The mean of chance_unexplained over cycles of `sizes` ranges.
double chance_share(const std::vector<int>& sizes, double bias_rate);

// The per-range bias rate estimated from the explained cycles alone: the rate
// at which the binomial means, truncated to the explained counts, add up to
// `disagreeing`. Unlike the rate over all cycles it is not raised by the
// cycles a wrong basin leaves unexplained (but a wrong basin raises it in the
// explained cycles too).
double bias_rate_of_explained(const std::vector<int>& sizes, long long disagreeing);

}  // namespace lprcal::internal
