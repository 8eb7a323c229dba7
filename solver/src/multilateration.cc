#include "multilateration.h"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>

namespace lprcal::internal {

namespace {

Anchor transponder_anchor(const Problem& problem, const State& state, int o) {
  const int t = problem.obs[o].transponder;
  return Anchor{state.transponder[t], problem.obs[o].range_m, problem.height_difference[t]};
}

}  // namespace

std::vector<Anchor> anchors_from_transponders(const Problem& problem, const State& state, int k) {
  std::vector<Anchor> anchors;
  for (int o = problem.cycle_begin[k]; o < problem.cycle_begin[k + 1]; ++o) {
    if (state.transponder_active[problem.obs[o].transponder] != 0) {
      anchors.push_back(transponder_anchor(problem, state, o));
    }
  }
  return anchors;
}

std::vector<Anchor> anchors_from_transponders(const Problem& problem, const State& state, int k,
                                              const std::vector<char>& allowed) {
  std::vector<Anchor> anchors;
  for (int o = problem.cycle_begin[k]; o < problem.cycle_begin[k + 1]; ++o) {
    if (allowed[o] != 0 && state.transponder_active[problem.obs[o].transponder] != 0) {
      anchors.push_back(transponder_anchor(problem, state, o));
    }
  }
  return anchors;
}

std::vector<Anchor> anchors_from_transponders(const Problem& problem, const State& state,
                                              const std::vector<int>& observations) {
  std::vector<Anchor> anchors;
  for (int o : observations) {
    if (state.transponder_active[problem.obs[o].transponder] != 0) {
      anchors.push_back(transponder_anchor(problem, state, o));
    }
  }
  return anchors;
}

bool lines_of_sight_cross(const Problem& problem, const std::vector<char>& allowed,
                          const State& state, int k) {
  Mat2 information = Mat2::Zero();
  for (int o = problem.cycle_begin[k]; o < problem.cycle_begin[k + 1]; ++o) {
    const int t = problem.obs[o].transponder;
    if (allowed[o] != 0 && state.transponder_active[t] != 0) {
      const Vec2 d = state.transponder[t] - state.position[k];
      const double dz = problem.height_difference[t];
      const Vec2 u = d / std::max(std::sqrt(d.squaredNorm() + dz * dz), 1e-9);
      information += u * u.transpose();
    }
  }
  // The smaller eigenvalue of a symmetric 2 x 2.
  const double mean = 0.5 * (information(0, 0) + information(1, 1));
  const double half_gap =
      std::hypot(0.5 * (information(0, 0) - information(1, 1)), information(0, 1));
  return mean - half_gap >= kMinCycleInformation;
}

std::vector<Anchor> anchors_from_positions(const Problem& problem, const State& state,
                                           const std::vector<int>& observations) {
  std::vector<Anchor> anchors;
  for (int o : observations) {
    const int k = problem.obs_cycle[o];
    if (state.position_active[k] != 0) {
      anchors.push_back(Anchor{state.position[k], problem.obs[o].range_m,
                               problem.height_difference[problem.obs[o].transponder]});
    }
  }
  return anchors;
}

Line principal_line(const std::vector<Anchor>& anchors) {
  Line line;
  if (anchors.empty()) {
    return line;
  }
  Vec2 centre = Vec2::Zero();
  for (const Anchor& a : anchors) {
    centre += a.point;
  }
  centre /= static_cast<double>(anchors.size());
  Mat2 scatter = Mat2::Zero();
  for (const Anchor& a : anchors) {
    const Vec2 d = a.point - centre;
    scatter += d * d.transpose();
  }
  scatter /= static_cast<double>(anchors.size());
  Eigen::SelfAdjointEigenSolver<Mat2> eigen(scatter);
  line.centre = centre;
  line.direction = eigen.eigenvectors().col(1);
  line.along_spread = std::sqrt(std::max(eigen.eigenvalues()(1), 0.0));
  line.across_spread = std::sqrt(std::max(eigen.eigenvalues()(0), 0.0));
  return line;
}

Vec2 mirror(const Line& line, const Vec2& point) {
  const Vec2 v = point - line.centre;
  return line.centre + 2.0 * v.dot(line.direction) * line.direction - v;
}

LinearFix linear_multilateration(const std::vector<Anchor>& anchors) {
  LinearFix fix;
  if (anchors.size() < 2) {
    return fix;
  }
  const Line line = principal_line(anchors);
  if (line.along_spread <= 0.0) {
    return fix;
  }
  const Vec2 u = line.direction;
  const Vec2 v(-u.y(), u.x());
  // In line coordinates P = c + s u + h v:  -2 a s - 2 b h + (s^2 + h^2) = rho^2 - a^2 - b^2.
  const bool collinear = line.across_spread < 0.05 * line.along_spread;
  const int unknowns = collinear ? 2 : 3;
  if (static_cast<int>(anchors.size()) < unknowns) {
    return fix;
  }
  Eigen::MatrixXd design(anchors.size(), unknowns);
  Eigen::VectorXd rhs(anchors.size());
  for (std::size_t j = 0; j < anchors.size(); ++j) {
    const Vec2 d = anchors[j].point - line.centre;
    const double a = d.dot(u);
    const double b = d.dot(v);
    const double rho2 =
        std::max(anchors[j].range_m * anchors[j].range_m - anchors[j].dz * anchors[j].dz, 0.0);
    design(j, 0) = -2.0 * a;
    if (collinear) {
      design(j, 1) = 1.0;
    } else {
      design(j, 1) = -2.0 * b;
      design(j, 2) = 1.0;
    }
    rhs(j) = rho2 - a * a - b * b;
  }
  const Eigen::VectorXd x = design.colPivHouseholderQr().solve(rhs);
  if (!x.allFinite()) {
    return fix;
  }
  if (collinear) {
    const double s = x(0);
    const double h = std::sqrt(std::max(x(1) - s * s, 0.0));
    fix.count = 2;
    fix.candidates[0] = line.centre + s * u + h * v;
    fix.candidates[1] = line.centre + s * u - h * v;
  } else {
    fix.count = 1;
    fix.candidates[0] = line.centre + x(0) * u + x(1) * v;
  }
  return fix;
}

PointFit fit_point(const std::vector<Anchor>& anchors, const Vec2& start, const RobustLoss& loss,
                   int max_iterations, const Vec2& prior, double prior_weight) {
  PointFit fit;
  fit.point = start;
  // The cost, with its Gauss-Newton Hessian h and gradient g.
  auto evaluate = [&](const Vec2& p, Mat2* h, Vec2* g) {
    RhoSum rho(loss);
    h->setZero();
    g->setZero();
    for (const Anchor& a : anchors) {
      const Vec2 d = p - a.point;
      const double range = std::sqrt(d.squaredNorm() + a.dz * a.dz);
      const double e = range - a.range_m;
      rho.add(e * e);
      const double w = loss.weight(e * e);
      const Vec2 u = d / std::max(range, 1e-9);
      *h += w * u * u.transpose();
      *g += w * e * u;
    }
    double cost = 0.5 * rho.total();
    if (prior_weight > 0.0) {
      cost += 0.5 * prior_weight * (p - prior).squaredNorm();
      *h += prior_weight * Mat2::Identity();
      *g += prior_weight * (p - prior);
    }
    return cost;
  };
  Mat2 h;
  Vec2 g;
  double cost = evaluate(fit.point, &h, &g);
  double lambda = 1e-3;
  for (int iteration = 0; iteration < max_iterations; ++iteration) {
    bool improved = false;
    while (lambda < 1e12) {
      Mat2 damped_h = h;
      damped_h(0, 0) += lambda * std::max(h(0, 0), 1e-9);
      damped_h(1, 1) += lambda * std::max(h(1, 1), 1e-9);
      Vec2 step = Vec2::Constant(std::numeric_limits<double>::quiet_NaN());
      if (solve_spd(damped_h, g, &step)) {
        step = -step;
      }
      const Vec2 candidate = fit.point + step;  // not finite where damped_h was singular
      // The candidate's Hessian and gradient in the same pass as its cost:
      // most steps are taken, and a second pass over the anchors for them
      // was a third of the fit's work.
      Mat2 candidate_h;
      Vec2 candidate_g;
      const double new_cost = evaluate(candidate, &candidate_h, &candidate_g);
      if (std::isfinite(new_cost) && new_cost < cost) {
        const double decrease = cost - new_cost;
        fit.point = candidate;
        h = candidate_h;
        g = candidate_g;
        cost = new_cost;
        lambda = std::max(lambda / 3.0, 1e-12);
        improved = true;
        if (step.norm() < 1e-7 || decrease < 1e-14 * (1.0 + cost)) {
          fit.converged = true;
        }
        break;
      }
      lambda *= 4.0;
    }
    if (!improved) {
      fit.converged = true;  // no descent direction left: a stationary point
      break;
    }
    if (fit.converged) {
      break;
    }
  }
  fit.cost = cost;
  fit.information = h;
  std::vector<double> residuals;
  residuals.reserve(anchors.size());
  for (const Anchor& a : anchors) {
    const Vec2 d = fit.point - a.point;
    residuals.push_back(std::abs(std::sqrt(d.squaredNorm() + a.dz * a.dz) - a.range_m));
  }
  if (!residuals.empty()) {
    std::nth_element(residuals.begin(), residuals.begin() + residuals.size() / 2, residuals.end());
    fit.median_abs_residual = residuals[residuals.size() / 2];
  }
  return fit;
}

int consensus_score(const std::vector<Anchor>& anchors, const Vec2& point, double inlier_limit) {
  int score = 0;
  for (const Anchor& a : anchors) {
    const Vec2 d = point - a.point;
    const double e = std::sqrt(d.squaredNorm() + a.dz * a.dz) - a.range_m;
    if (std::abs(e) <= inlier_limit) {
      ++score;
    } else if (e > 0.0) {
      score -= 2;  // measured shorter than the point allows: no reflection does that
    }
  }
  return score;
}

namespace {

// Hypothesise and test (RANSAC) over triples of anchors: multipath can
// lengthen a third of one transponder's ranges for a while, and a start from
// all of them lands between the two explanations. The triple whose closed-form
// point agrees with the most ranges wins. Deterministic: the triples are drawn
// by a fixed-seed generator.
bool consensus_start(const std::vector<Anchor>& anchors, double inlier_limit, Vec2* start) {
  constexpr int kTrials = 60;
  const std::size_t n = anchors.size();
  if (n < 8) {
    return false;
  }
  std::uint64_t state = 0x9e3779b97f4a7c15ULL ^ n;
  auto next = [&state, n]() {
    state ^= state << 13;
    state ^= state >> 7;
    state ^= state << 17;
    return static_cast<std::size_t>(state % n);
  };
  int best_count = -1;
  for (int trial = 0; trial < kTrials; ++trial) {
    const std::vector<Anchor> triple{anchors[next()], anchors[next()], anchors[next()]};
    const LinearFix fix = linear_multilateration(triple);
    for (int c = 0; c < fix.count; ++c) {
      const int count = consensus_score(anchors, fix.candidates[c], inlier_limit);
      if (count > best_count) {
        best_count = count;
        *start = fix.candidates[c];
      }
    }
  }
  return best_count >= 3;
}

}  // namespace

LocatedPoint locate_point(const std::vector<Anchor>& anchors, const RobustLoss& loss) {
  LocatedPoint located;
  // Candidates are ranked by consensus first, robust cost second: with one
  // side of the ranges lengthened by a long burst of multipath, the robust
  // cost alone can prefer a point between the two explanations.
  const double inlier_limit = 3.0 * loss.scale;
  int best_score = std::numeric_limits<int>::min();
  auto consider = [&](const PointFit& fit) {
    if (!fit.point.allFinite()) {
      return;
    }
    const int score = consensus_score(anchors, fit.point, inlier_limit);
    if (!located.ok || score > best_score ||
        (score == best_score && fit.cost < located.best.cost)) {
      located.best = fit;
      located.ok = true;
      best_score = score;
    }
  };
  Vec2 consensus;
  if (consensus_start(anchors, inlier_limit, &consensus)) {
    consider(fit_point(anchors, consensus, loss));
  }
  std::vector<Anchor> inliers = anchors;
  for (int pass = 0; pass < 3; ++pass) {
    const LinearFix fix = linear_multilateration(inliers);
    const Line line = principal_line(inliers);
    for (int c = 0; c < fix.count; ++c) {
      for (int side = 0; side < 2; ++side) {
        const Vec2 start = side == 0 ? fix.candidates[c] : mirror(line, fix.candidates[c]);
        consider(fit_point(anchors, start, loss));
      }
    }
    if (!located.ok) {
      return located;
    }
    // Keep the anchors that agree with the best fit so far and start again from them.
    const double limit = std::max(3.0 * located.best.median_abs_residual, 3.0 * loss.scale);
    std::vector<Anchor> agreeing;
    for (const Anchor& a : anchors) {
      const Vec2 d = located.best.point - a.point;
      if (std::abs(std::sqrt(d.squaredNorm() + a.dz * a.dz) - a.range_m) <= limit) {
        agreeing.push_back(a);
      }
    }
    if (agreeing.size() == inliers.size() || agreeing.size() < 3) {
      break;
    }
    inliers = std::move(agreeing);
  }
  const Line line = principal_line(inliers);
  const PointFit other = fit_point(anchors, mirror(line, located.best.point), loss);
  located.mirror_cost =
      other.point.allFinite() && (other.point - located.best.point).norm() > 3.0 * loss.scale
          ? other.cost
          : std::numeric_limits<double>::infinity();
  return located;
}

}  // namespace lprcal::internal
