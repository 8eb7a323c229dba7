#include "unexplained_cycles.h"

#include <algorithm>
#include <cmath>
#include <vector>

#include "multilateration.h"
#include "objectives.h"

namespace lprcal::internal {

namespace {

// Fewest agreeing ranges that explain a cycle of n.
int agreeing_needed(int n) {
  return std::max(3, (n + 1) / 2);
}

// Expected disagreeing ranges of an explained cycle of n ranges, each biased
// with probability q: the binomial mean truncated to the explained counts.
double explained_disagreement(int n, double q) {
  double mass = 0.0;
  double mean = 0.0;
  double binomial = 1.0;  // C(n, b)
  for (int b = 0; b <= n - agreeing_needed(n); ++b) {
    const double pb = binomial * std::pow(q, b) * std::pow(1.0 - q, n - b);
    mass += pb;
    mean += b * pb;
    binomial = binomial * (n - b) / (b + 1);
  }
  return mass > 0.0 ? mean / mass : 0.0;
}

}  // namespace

double chance_unexplained(int ranges, double bias_rate) {
  const int needed = agreeing_needed(ranges);
  if (ranges < needed) {
    return 1.0;
  }
  const double p = std::clamp(1.0 - bias_rate, 0.0, 1.0);
  // P(agreeing < needed) = sum over a < needed of C(n, a) p^a (1 - p)^(n - a).
  double tail = 0.0;
  double binomial = 1.0;  // C(n, a)
  for (int a = 0; a < needed; ++a) {
    tail += binomial * std::pow(p, a) * std::pow(1.0 - p, ranges - a);
    binomial = binomial * (ranges - a) / (a + 1);
  }
  return std::min(tail, 1.0);
}

double chance_share(const std::vector<int>& sizes, double bias_rate) {
  double sum = 0.0;
  for (int n : sizes) {
    sum += chance_unexplained(n, bias_rate);
  }
  return sizes.empty() ? 0.0 : sum / static_cast<double>(sizes.size());
}

double bias_rate_of_explained(const std::vector<int>& sizes, long long disagreeing) {
  if (sizes.empty()) {
    return 0.0;
  }
  // The truncated means grow with the rate: bisection.
  double low = 0.0;
  double high = 0.5;
  for (int i = 0; i < 40; ++i) {
    const double q = 0.5 * (low + high);
    double expected = 0.0;
    for (int n : sizes) {
      expected += explained_disagreement(n, q);
    }
    (expected < static_cast<double>(disagreeing) ? low : high) = q;
  }
  return 0.5 * (low + high);
}

UnexplainedCycles count_unexplained_cycles(const Problem& problem, const State& state,
                                           double sigma) {
  const double limit = std::max(4.0 * sigma, 0.1);
  const RobustLoss loss{Loss::kCauchy, limit};
  UnexplainedCycles result;
  for (int k = 0; k < problem.num_cycles(); ++k) {
    const std::vector<Anchor> anchors = anchors_from_transponders(problem, state, k);
    const int n = static_cast<int>(anchors.size());
    if (n < 3) {
      continue;
    }
    ++result.eligible;
    result.eligible_sizes.push_back(n);
    result.ranges += n;
    Vec2 point = state.position[k];
    if (state.position_active[k] == 0) {
      const LocatedPoint located = locate_point(anchors, loss);
      if (!located.ok) {
        ++result.unexplained;
        result.disagreeing += n;
        continue;
      }
      point = located.best.point;
    }
    // Explained: at least three ranges, and most of them, agree with the position.
    int agreeing = 0;
    for (const Anchor& a : anchors) {
      const Vec2 d = point - a.point;
      agreeing += std::abs(std::sqrt(d.squaredNorm() + a.dz * a.dz) - a.range_m) <= limit;
    }
    result.disagreeing += n - agreeing;
    if (agreeing < 3 || 2 * agreeing < n) {
      ++result.unexplained;
    } else {
      result.explained_sizes.push_back(n);
      result.explained_disagreeing += n - agreeing;
    }
  }
  return result;
}

}  // namespace lprcal::internal
