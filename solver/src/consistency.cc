// Post-solve consistency tests (consistency.h). Measured on the cases that
// slipped through before (docs/solver.md, "Consistency of the result"):
// - a wrong range scale absorbed by a scaled geometry (seed site, real-world
//   effects, seed 5): every transponder 0.3-1.8 m off, the pooled runs test
//   at z = -5.4 where correct solves stay within +-2.7;
// - a distorted frame held by one known transponder (seed site, seed 5,
//   80 start blocks): the known transponder's residuals 12.6 standard errors
//   above the others', where correct solves stay below 3.8.
// A straight track's undecided sides are not inconsistent: the ambiguity
// classification (ambiguity.h) reports them.

#include "consistency.h"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "objectives.h"

namespace lprcal::internal {

namespace {

struct RunsCount {
  double runs = 0.0;
  double expected = 0.0;
  double variance = 0.0;
};

// Wald-Wolfowitz: the number of runs of equal signs in a sequence of n1
// positive and n2 negative values, against its distribution under
// independence (exact mean and variance given n1 and n2).
RunsCount count_runs(const std::vector<double>& residuals) {
  RunsCount count;
  double n1 = 0.0;
  double n2 = 0.0;
  int previous = 0;
  for (double e : residuals) {
    const int sign = e > 0.0 ? 1 : (e < 0.0 ? -1 : 0);
    if (sign == 0) {
      continue;
    }
    (sign > 0 ? n1 : n2) += 1.0;
    if (sign != previous) {
      count.runs += 1.0;
    }
    previous = sign;
  }
  const double n = n1 + n2;
  if (n1 < 1.0 || n2 < 1.0) {
    return RunsCount{};
  }
  count.expected = 2.0 * n1 * n2 / n + 1.0;
  count.variance = 2.0 * n1 * n2 * (2.0 * n1 * n2 - n) / (n * n * (n - 1.0));
  return count;
}

std::string id_list(const Problem& problem, const std::vector<int>& transponders,
                    std::size_t at_most) {
  std::string text;
  const std::size_t shown = std::min(at_most, transponders.size());
  for (std::size_t i = 0; i < shown; ++i) {
    if (i > 0) {
      text += i + 1 == shown && shown == transponders.size() ? " and " : ", ";
    }
    text += std::to_string(problem.transponder_ids[transponders[i]]);
  }
  if (shown < transponders.size()) {
    text += " and " + std::to_string(transponders.size() - shown) + " more";
  }
  return text;
}

}  // namespace

ConsistencyReport check_consistency(const Problem& problem, const State& state,
                                    const std::vector<char>& allowed,
                                    const ConsistencyOptions& options) {
  ConsistencyReport report;
  const int p = problem.num_transponders();
  // The used residuals of every transponder in drive order (cycles are sorted).
  std::vector<std::vector<double>> residuals(p);
  std::vector<std::vector<int>> observations(p);
  for (int k = 0; k < problem.num_cycles(); ++k) {
    if (state.position_active[k] == 0) {
      continue;
    }
    for (int o = problem.cycle_begin[k]; o < problem.cycle_begin[k + 1]; ++o) {
      const int t = problem.obs[o].transponder;
      if (allowed[o] == 0 || state.transponder_active[t] == 0) {
        continue;
      }
      residuals[t].push_back(problem.obs[o].range_m -
                             predicted_range(problem, state, problem.obs[o], k));
      observations[t].push_back(o);
    }
  }

  // Second and fourth moments pooled over every transponder: each one is
  // compared with the others, in units of its own standard error (the fourth
  // moment makes that error right for the truncated, slightly heavy-tailed
  // distribution the residual test leaves).
  double sum2 = 0.0;
  double sum4 = 0.0;
  int total = 0;
  RunsCount pooled;
  constexpr int kMinResiduals = 20;
  for (int t = 0; t < p; ++t) {
    const int n = static_cast<int>(residuals[t].size());
    if (n < kMinResiduals) {
      continue;
    }
    for (double e : residuals[t]) {
      sum2 += e * e;
      sum4 += e * e * e * e;
    }
    total += n;
    const RunsCount runs = count_runs(residuals[t]);
    pooled.runs += runs.runs;
    pooled.expected += runs.expected;
    pooled.variance += runs.variance;
  }
  report.residuals = total;
  if (total == 0 || pooled.variance <= 0.0 || sum2 <= 0.0) {
    return report;
  }
  report.runs_z = (pooled.runs - pooled.expected) / std::sqrt(pooled.variance);
  const double m2 = sum2 / total;
  const double kurtosis = (sum4 / total) / (m2 * m2);
  for (int t = 0; t < p; ++t) {
    const int n = static_cast<int>(residuals[t].size());
    if (n < kMinResiduals) {
      continue;
    }
    TransponderConsistency row;
    row.transponder = t;
    row.residuals = n;
    const RunsCount runs = count_runs(residuals[t]);
    row.runs_z = runs.variance > 0.0 ? (runs.runs - runs.expected) / std::sqrt(runs.variance) : 0.0;
    double own2 = 0.0;
    for (double e : residuals[t]) {
      own2 += e * e;
    }
    const double others = total > n ? (sum2 - own2) / (total - n) : m2;
    if (others > 0.0) {
      row.misfit_z = (own2 / n / others - 1.0) / std::sqrt(std::max(kurtosis - 1.0, 0.5) / n);
    }
    report.per_transponder.push_back(row);
  }

  // The largest of p such statistics grows as sqrt(2 ln p); the factor is
  // what the residual test's heavy tails need (largest measured: 3.6 of 20-30
  // transponders, 5.6 of the port's 604, i.e. 1.5 x sqrt(2 ln p)).
  const double tested = static_cast<double>(report.per_transponder.size());
  const double misfit_limit =
      std::max(options.max_misfit_z, 2.5 * std::sqrt(2.0 * std::log(std::max(tested, 2.0))));
  char detail[200];
  std::vector<int> misfit;
  std::vector<TransponderConsistency> by_misfit = report.per_transponder;
  std::sort(by_misfit.begin(), by_misfit.end(),
            [](const auto& a, const auto& b) { return a.misfit_z > b.misfit_z; });
  for (const TransponderConsistency& row : by_misfit) {
    if (row.misfit_z > misfit_limit) {
      misfit.push_back(row.transponder);
    }
  }
  if (!misfit.empty()) {
    std::snprintf(detail, sizeof detail,
                  " fit%s the reconstruction %.1f standard errors worse than the other "
                  "transponders (limit %.1f): the geometry is bent around %s",
                  misfit.size() == 1 ? "s" : "", by_misfit.front().misfit_z, misfit_limit,
                  misfit.size() == 1 ? "it" : "them");
    report.reason = "transponder" + std::string(misfit.size() == 1 ? " " : "s ") +
                    id_list(problem, misfit, 5) + detail;
    report.inconsistent = misfit;
  } else if (report.runs_z < -options.max_runs_deficit_z) {
    // Name where the misfit runs longest: the transponders with the fewest sign changes.
    std::vector<TransponderConsistency> by_runs = report.per_transponder;
    std::sort(by_runs.begin(), by_runs.end(),
              [](const auto& a, const auto& b) { return a.runs_z < b.runs_z; });
    for (const TransponderConsistency& row : by_runs) {
      if (row.runs_z < -2.0 || report.inconsistent.size() < 3) {
        report.inconsistent.push_back(row.transponder);
      }
    }
    std::snprintf(detail, sizeof detail,
                  ": the residuals keep one sign over long stretches of the drive (runs test z = "
                  "%.1f, limit %.1f), a wrong local minimum rather than a consistent survey",
                  report.runs_z, -options.max_runs_deficit_z);
    report.reason = "worst at transponders " + id_list(problem, report.inconsistent, 5) + detail;
  }
  return report;
}

}  // namespace lprcal::internal
