#include "ambiguity.h"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <atomic>
#include <cmath>
#include <limits>

#include "block_system.h"
#include "multilateration.h"
#include "uncertainty.h"

namespace lprcal::internal {

namespace {

struct LeastSquaresFit {
  Vec2 point = Vec2::Zero();
  double cost = 0.0;  // sum of squared range residuals, m^2
};

double squared_residuals(const std::vector<Anchor>& anchors, const Vec2& point) {
  double sum = 0.0;
  for (const Anchor& a : anchors) {
    const double e = std::sqrt((point - a.point).squaredNorm() + a.dz * a.dz) - a.range_m;
    sum += e * e;
  }
  return sum;
}

// Plain least squares on the transponder alone, the antenna positions held:
// both candidates are judged on the same ranges by the same rule. A known
// coordinate stays at its value.
LeastSquaresFit fit_with_drive_held(const std::vector<Anchor>& anchors, const Vec2& start,
                                    const std::array<bool, 2>& fixed) {
  LeastSquaresFit fit;
  fit.point = start;
  fit.cost = squared_residuals(anchors, start);
  double lambda = 1e-6;
  for (int iteration = 0; iteration < 50; ++iteration) {
    Mat2 normal = Mat2::Zero();
    Vec2 gradient = Vec2::Zero();
    for (const Anchor& a : anchors) {
      const Vec2 d = fit.point - a.point;
      const double rho = std::sqrt(d.squaredNorm() + a.dz * a.dz);
      const Vec2 j = d / std::max(rho, 1e-9);
      normal += j * j.transpose();
      gradient += j * (rho - a.range_m);
    }
    for (int c = 0; c < 2; ++c) {
      if (fixed[c]) {
        normal.row(c).setZero();
        normal.col(c).setZero();
        normal(c, c) = 1.0;
        gradient(c) = 0.0;
      }
    }
    bool improved = false;
    for (int tries = 0; tries < 10 && !improved; ++tries) {
      Mat2 damped = normal;
      damped.diagonal() *= 1.0 + lambda;
      Vec2 step = Vec2::Constant(std::numeric_limits<double>::quiet_NaN());
      solve_spd(damped, -gradient, &step);  // left not finite where damped is singular
      const Vec2 candidate = fit.point + step;
      const double cost = squared_residuals(anchors, candidate);
      if (step.allFinite() && cost <= fit.cost) {
        const double decrease = fit.cost - cost;
        fit.point = candidate;
        fit.cost = cost;
        lambda = std::max(lambda / 10.0, 1e-9);
        improved = true;
        if (decrease <= 1e-12 * std::max(cost, 1e-12) || step.norm() < 1e-7) {
          return fit;
        }
      } else {
        lambda *= 10.0;
      }
    }
    if (!improved) {
      break;
    }
  }
  return fit;
}

std::vector<std::vector<int>> used_observations_by_transponder(const Problem& problem,
                                                               const State& state,
                                                               const std::vector<char>& allowed) {
  std::vector<std::vector<int>> by_transponder(problem.num_transponders());
  for (int k = 0; k < problem.num_cycles(); ++k) {
    if (state.position_active[k] == 0) {
      continue;
    }
    for (int o = problem.cycle_begin[k]; o < problem.cycle_begin[k + 1]; ++o) {
      if (allowed[o] != 0) {
        by_transponder[problem.obs[o].transponder].push_back(o);
      }
    }
  }
  return by_transponder;
}

}  // namespace

MirrorTest test_mirror_with_anchors(const std::vector<Anchor>& anchors, const Vec2& solved,
                                    const std::array<bool, 2>& fixed, const Vec2& known,
                                    double sigma0_squared, double same_point_m) {
  MirrorTest test;
  if (anchors.size() < 3) {
    return test;
  }
  const Line line = principal_line(anchors);
  Vec2 start = mirror(line, solved);
  for (int c = 0; c < 2; ++c) {
    if (fixed[c]) {
      start(c) = known(c);
    }
  }
  const LeastSquaresFit here = fit_with_drive_held(anchors, solved, fixed);
  const LeastSquaresFit there = fit_with_drive_held(anchors, start, fixed);
  test.tested = true;
  test.alternative = there.point;
  test.cost_difference = (there.cost - here.cost) / sigma0_squared;
  test.distinct = there.point.allFinite() && (there.point - here.point).norm() > same_point_m;
  return test;
}

// Where a joint refinement from the mirror image found it alike, the mirror
// had cost at most 502 sigma0^2 per range more with the drive held
// (per-cycle straight seed 1; docs/solver.md has the figures). Twenty times
// that is decided without one: each such refinement seen (priors, loop, seed
// site, figure eight) fell back to the solution or stayed 20-93 per range worse.
constexpr double kMirrorHeldDecided = 10000.0;

// Alike: statistically indistinguishable, or worse by less than one range
// variance per range. The second half is what a straight drive measures: the
// drive reconstructed with the transponder on either side bends a little to
// it (a bend is observed only to second order along a line), so re-fitted
// from one flip the mirror image never quite reaches the exact fit it has on
// the straight truth; its ranges differ by a fraction of the noise, never by
// more (docs/solver.md has the measured figures).
bool mirror_fits_alike(double cost_difference, std::size_t ranges) {
  return cost_difference <= std::max(kMirrorChiSquare, static_cast<double>(ranges));
}

namespace {

double median(std::vector<double> values) {
  if (values.empty()) {
    return 0.0;
  }
  std::nth_element(values.begin(), values.begin() + values.size() / 2, values.end());
  return values[values.size() / 2];
}

}  // namespace

MirrorTest test_mirror_image(const Problem& problem, const State& state,
                             const std::vector<char>& allowed, int t, double sigma0_squared) {
  std::vector<int> observations;
  for (int o = 0; o < problem.num_obs(); ++o) {
    if (problem.obs[o].transponder == t && allowed[o] != 0) {
      observations.push_back(o);
    }
  }
  return test_mirror_with_anchors(anchors_from_positions(problem, state, observations),
                                  state.transponder[t], problem.fixed[t], problem.known[t],
                                  sigma0_squared, 0.0);
}

void classify_degenerate_geometry(const std::vector<TransponderGeometry>& geometry,
                                  const Site& site, const RefinementFrom& refine_from,
                                  Survey* survey, int threads) {
  Summary& summary = survey->summary;
  const double sigma0_squared =
      site.range_sigma_m * site.range_sigma_m * std::max(1.0, summary.variance_factor);
  // Each row's own look (observable, its mirror image with the drive held)
  // reads only its geometry: taken on the cores first (the port's 604 were
  // 0.12 s on one), the joint refinements after it in row order as before.
  struct Look {
    bool observable = false;
    MirrorTest held;
  };
  std::vector<Look> looks(geometry.size());
  const int rows = static_cast<int>(geometry.size());
  WorkerPool pool(thread_count(threads, rows));
  std::atomic<int> next{0};
  pool.run(pool.size(), [&](int /*worker*/, int /*begin*/, int /*end*/) {
    for (int t = next++; t < rows; t = next++) {
      const TransponderResult& row = survey->transponders[static_cast<std::size_t>(t)];
      if (row.status != TransponderStatus::kOk && row.status != TransponderStatus::kPoor) {
        continue;
      }
      const TransponderGeometry& g = geometry[static_cast<std::size_t>(t)];
      const std::vector<Anchor>& anchors = g.anchors;
      // A linearised covariance describes errors small against the distances
      // they were measured over; a 95 % radius of a fifth of the typical
      // horizontal distance to the antenna is no position any more.
      std::vector<double> distances;
      distances.reserve(anchors.size());
      for (const Anchor& a : anchors) {
        distances.push_back((g.solved - a.point).norm());
      }
      const double typical_distance = median(distances);
      Look& look = looks[static_cast<std::size_t>(t)];
      look.observable = anchors.size() >= 3 && row.error_radius95_m <= 0.2 * typical_distance;
      if (look.observable) {
        // Two candidates within the tolerance of each other are one answer.
        look.held = test_mirror_with_anchors(anchors, g.solved, g.fixed, g.known, sigma0_squared,
                                             site.tolerance_m);
      }
    }
  });
  double solved_cost = kNotGiven;  // the joint cost of the solution, refined once when needed
  for (std::size_t t = 0; t < geometry.size(); ++t) {
    TransponderResult& row = survey->transponders[t];
    if (row.status != TransponderStatus::kOk && row.status != TransponderStatus::kPoor) {
      continue;
    }
    const TransponderGeometry& g = geometry[t];
    const std::vector<Anchor>& anchors = g.anchors;
    if (!looks[t].observable) {
      row.x_m = row.y_m = row.sigma_x_m = row.sigma_y_m = row.cov_xy_m2 = kNotGiven;
      row.error_radius95_m = kNotGiven;
      row.status = TransponderStatus::kUnobservable;
      continue;
    }
    const MirrorTest& held = looks[t].held;
    if (!held.tested || !held.distinct) {
      continue;  // the mirror image is no minimum even for this drive: the drive decides
    }
    if (held.cost_difference > kMirrorHeldDecided * static_cast<double>(anchors.size())) {
      continue;  // far beyond what the drive bending to the mirror image ever gave back
    }
    if (std::isnan(solved_cost)) {
      Vec2 unmoved = g.solved;
      solved_cost = refine_from(-1, &unmoved);
    }
    Vec2 refined_mirror = held.alternative;
    const double mirrored_cost = refine_from(static_cast<int>(t), &refined_mirror);
    MirrorTest test;
    test.alternative = refined_mirror;
    test.cost_difference = 2.0 * (mirrored_cost - solved_cost) / sigma0_squared;
    test.distinct =
        test.alternative.allFinite() && (test.alternative - g.solved).norm() > site.tolerance_m;
    if (!std::isfinite(test.cost_difference) || !test.distinct ||
        !mirror_fits_alike(test.cost_difference, anchors.size())) {
      continue;
    }
    const Vec2 solved(row.x_m, row.y_m);
    if (test.cost_difference < 0.0) {
      // The mirror image fits better: it is the first candidate (decisively
      // better, the only one). The covariance is reflected with it.
      const Line line = principal_line(anchors);
      const Vec2 normal(-line.direction.y(), line.direction.x());
      const Mat2 reflection = Mat2::Identity() - 2.0 * normal * normal.transpose();
      Mat2 covariance;
      covariance << row.sigma_x_m * row.sigma_x_m, row.cov_xy_m2, row.cov_xy_m2,
          row.sigma_y_m * row.sigma_y_m;
      covariance = reflection * covariance * reflection.transpose();
      row.x_m = test.alternative.x();
      row.y_m = test.alternative.y();
      row.sigma_x_m = std::sqrt(std::max(covariance(0, 0), 0.0));
      row.sigma_y_m = std::sqrt(std::max(covariance(1, 1), 0.0));
      row.cov_xy_m2 = covariance(0, 1);
      if (!mirror_fits_alike(-test.cost_difference, anchors.size())) {
        continue;
      }
    }
    row.status = TransponderStatus::kAmbiguous;
    const Vec2 other = test.cost_difference < 0.0 ? solved : test.alternative;
    row.x_alt_m = other.x();
    row.y_alt_m = other.y();
  }
  recount_statuses(survey);
}

void classify_degenerate_geometry(const Problem& problem, const Site& site, const State& state,
                                  const std::vector<char>& allowed,
                                  const JointRefinement& refine_jointly, Survey* survey,
                                  int threads) {
  const std::vector<std::vector<int>> by_transponder =
      used_observations_by_transponder(problem, state, allowed);
  const int p = problem.num_transponders();
  std::vector<TransponderGeometry> geometry(static_cast<std::size_t>(p));
  WorkerPool pool(thread_count(threads, p));
  std::atomic<int> next{0};
  pool.run(pool.size(), [&](int /*worker*/, int /*begin*/, int /*end*/) {
    for (int t = next++; t < p; t = next++) {
      TransponderGeometry& g = geometry[static_cast<std::size_t>(t)];
      g.anchors =
          anchors_from_positions(problem, state, by_transponder[static_cast<std::size_t>(t)]);
      g.solved = state.transponder[t];
      g.fixed = problem.fixed[t];
      g.known = problem.known[t];
    }
  });
  const RefinementFrom refine_from = [&](int t, Vec2* position) {
    State refined = state;
    if (t >= 0) {
      refined.transponder[t] = *position;
    }
    const double cost = refine_jointly(&refined);
    if (t >= 0) {
      *position = refined.transponder[t];
    }
    return cost;
  };
  classify_degenerate_geometry(geometry, site, refine_from, survey, threads);
}

}  // namespace lprcal::internal
