#include "objectives.h"

#include <cmath>

namespace lprcal::internal {

double RobustLoss::rho(double s) const {
  const double c2 = scale * scale;
  switch (type) {
    case Loss::kCauchy:
      return c2 * std::log1p(s / c2);
    case Loss::kHuber:
      return s <= c2 ? s : 2.0 * scale * std::sqrt(s) - c2;
    case Loss::kNone:
      return s;
  }
  return s;
}

double RangeObjective::cost(const State& state, const ActiveSet& active) const {
  const int chunks = workers_ != nullptr ? workers_->size() : 1;
  partial_cost_.assign(static_cast<std::size_t>(chunks), 0.0);
  split_over(workers_, problem_.num_cycles(), [&](int worker, int begin, int end) {
    RhoSum total(loss_);
    for (int k = begin; k < end; ++k) {
      if (active.position_active[k] == 0) {
        continue;
      }
      for (int o = problem_.cycle_begin[k]; o < problem_.cycle_begin[k + 1]; ++o) {
        if (active.obs_used[o] == 0) {
          continue;
        }
        const Observation& obs = problem_.obs[o];
        const double e = predicted_range(problem_, state, obs, k) - obs.range_m;
        total.add_residual(e);
      }
    }
    partial_cost_[static_cast<std::size_t>(worker)] = total.total();
  });
  double total = 0.0;
  for (double part : partial_cost_) {
    total += part;
  }
  return 0.5 * (total + prior_cost(problem_, state, active));
}

bool RangeObjective::cycle_costs(const State& state, const std::vector<Vec2>& positions,
                                 const ActiveSet& active, std::vector<double>* per_cycle) const {
  per_cycle->resize(static_cast<std::size_t>(problem_.num_cycles()));
  split_over(workers_, problem_.num_cycles(), [&](int /*worker*/, int begin, int end) {
    for (int k = begin; k < end; ++k) {
      if (active.position_active[k] != 0) {
        (*per_cycle)[static_cast<std::size_t>(k)] = cycle_cost(state, active, k, positions[k]);
      }
    }
  });
  return true;
}

double RangeObjective::cycle_cost(const State& state, const ActiveSet& active, int k,
                                  const Vec2& position) const {
  RhoSum total(loss_);
  for (int o = problem_.cycle_begin[k]; o < problem_.cycle_begin[k + 1]; ++o) {
    if (active.obs_used[o] != 0) {
      const Observation& obs = problem_.obs[o];
      const Vec2 d = state.transponder[obs.transponder] - position;
      const double dz = problem_.height_difference[obs.transponder];
      total.add_residual(std::sqrt(d.squaredNorm() + dz * dz) - obs.range_m);
    }
  }
  return 0.5 * total.total();
}

double RangeObjective::settle_position(const State& state, const ActiveSet& active, int k,
                                       Vec2* position) const {
  // A cycle alone is cheap to iterate to its minimum: a few ranges each. Its
  // IRLS model majorises the robust loss, so from a settled transponder set
  // the steps rarely fail; a failed one is retried more damped.
  constexpr int kIterations = 20;
  constexpr double kRelativeDecrease = 1e-12;
  Vec2 point = *position;
  const double start = cycle_cost(state, active, k, point);
  double current = start;
  if (!std::isfinite(current)) {
    return 0.0;
  }
  bool moved = false;
  double lambda = 1e-4;
  for (int iteration = 0; iteration < kIterations && lambda < 1e8; ++iteration) {
    Mat2 normal = Mat2::Zero();
    Vec2 gradient = Vec2::Zero();
    for (int o = problem_.cycle_begin[k]; o < problem_.cycle_begin[k + 1]; ++o) {
      if (active.obs_used[o] == 0) {
        continue;
      }
      const Observation& obs = problem_.obs[o];
      const Vec2 d = state.transponder[obs.transponder] - point;
      const double dz = problem_.height_difference[obs.transponder];
      const double range = std::sqrt(d.squaredNorm() + dz * dz);
      const double e = range - obs.range_m;
      const double w = loss_.residual_weight(e);
      const Vec2 u = d / std::max(range, 1e-9);
      normal += w * u * u.transpose();
      gradient -= w * e * u;
    }
    Mat2 damped = normal;
    damped(0, 0) += lambda * std::max(std::abs(normal(0, 0)), 1e-6);
    damped(1, 1) += lambda * std::max(std::abs(normal(1, 1)), 1e-6);
    Vec2 step;
    if (!solve_spd(damped, -gradient, &step, 1e-12)) {
      return 0.0;  // as before: the position is left where it was
    }
    const Vec2 candidate = point + step;
    const double cost = cycle_cost(state, active, k, candidate);
    if (!(cost < current)) {
      lambda *= 10.0;
      continue;
    }
    const double decrease = current - cost;
    point = candidate;
    current = cost;
    moved = true;
    lambda = std::max(lambda / 10.0, 1e-12);
    if (decrease <= kRelativeDecrease * current) {
      break;
    }
  }
  if (!moved) {
    return 0.0;
  }
  *position = point;
  return start - current;
}

// Priors are Gaussian, not robust: a prior the ranges contradict must pull
// visibly (and be named by the known-coordinate check), not be quietly
// down-weighted into the loss's tail.
double prior_cost(const Problem& problem, const State& state, const ActiveSet& active) {
  double total = 0.0;
  for (int t = 0; t < problem.num_transponders(); ++t) {
    for (int c = 0; c < 2; ++c) {
      if (problem.has_prior(t, c) && active.transponder_free[2 * t + c] != 0) {
        const double e =
            problem.prior_weight[t][c] * (state.transponder[t](c) - problem.known[t](c));
        total += e * e;
      }
    }
  }
  return total;
}

void RangeObjective::linearize(const State& state, const ActiveSet& active,
                               BlockSystem* system) const {
  system->reset(problem_);
  const int p = problem_.num_transponders();
  const std::size_t chunks = workers_ != nullptr ? static_cast<std::size_t>(workers_->size()) : 1;
  partial_tt_.resize(chunks);
  partial_gt_.resize(chunks);
  split_over(workers_, problem_.num_cycles(), [&](int worker, int begin, int end) {
    // The first worker adds into the system itself, the others into their own blocks.
    std::vector<Mat2>& tt = worker == 0 ? system->tt : partial_tt_[worker];
    std::vector<Vec2>& gt = worker == 0 ? system->gt : partial_gt_[worker];
    if (worker != 0) {
      tt.assign(p, Mat2::Zero());
      gt.assign(p, Vec2::Zero());
    }
    for (int k = begin; k < end; ++k) {
      if (active.position_active[k] == 0) {
        continue;
      }
      Mat2& bb = system->bb[k];
      Vec2& gb = system->gb[k];
      bb.setZero();
      gb.setZero();
      for (int o = problem_.cycle_begin[k]; o < problem_.cycle_begin[k + 1]; ++o) {
        if (active.obs_used[o] == 0) {
          continue;
        }
        const Observation& obs = problem_.obs[o];
        const Vec2 d = state.transponder[obs.transponder] - state.position[k];
        const double dz = problem_.height_difference[obs.transponder];
        const double range = std::sqrt(d.squaredNorm() + dz * dz);
        const double e = range - obs.range_m;
        const double w = loss_.residual_weight(e);
        const double curvature =
            curvature_ == LossCurvature::kIrls ? w : loss_.residual_second_order_weight(e);
        // de/dT = d / range = -de/dB
        const Vec2 u = d / std::max(range, 1e-9);
        const Mat2 uu = curvature * u * u.transpose();
        tt[obs.transponder] += uu;
        bb += uu;
        system->tb[o] = -uu;
        gt[obs.transponder] += w * e * u;
        gb -= w * e * u;
      }
    }
  });
  for (std::size_t w = 1; w < chunks; ++w) {
    for (int t = 0; t < p; ++t) {
      system->tt[t] += partial_tt_[w][t];
      system->gt[t] += partial_gt_[w][t];
    }
  }
  for (int t = 0; t < p; ++t) {
    for (int c = 0; c < 2; ++c) {
      if (problem_.has_prior(t, c) && active.transponder_free[2 * t + c] != 0) {
        const double w2 = problem_.prior_weight[t][c] * problem_.prior_weight[t][c];
        system->tt[t](c, c) += w2;
        system->gt[t](c) += w2 * (state.transponder[t](c) - problem_.known[t](c));
      }
    }
  }
}

double SeedObjective::cost(const State& state, const ActiveSet& active) const {
  double total = 0.0;
  for (int k = 0; k < problem_.num_cycles(); ++k) {
    if (active.position_active[k] == 0) {
      continue;
    }
    for (int o = problem_.cycle_begin[k]; o < problem_.cycle_begin[k + 1]; ++o) {
      if (active.obs_used[o] == 0) {
        continue;
      }
      const Observation& obs = problem_.obs[o];
      const Vec2 d = state.transponder[obs.transponder] - state.position[k];
      const double dz = problem_.height_difference[obs.transponder];
      const double r2 = obs.range_m * obs.range_m;
      const double f = r2 - d.squaredNorm() - dz * dz;
      total += (10.0 / r2) * f * f;
    }
  }
  for (int t = 0; t < problem_.num_transponders(); ++t) {
    if (state.transponder_active[t] == 0) {
      continue;
    }
    for (int c = 0; c < 2; ++c) {
      if (problem_.fixed[t][c]) {
        const double delta = state.transponder[t](c) - problem_.known[t](c);
        total += gamma_ * delta * delta * delta * delta;
      }
    }
  }
  return total;
}

void SeedObjective::linearize(const State& state, const ActiveSet& active,
                              BlockSystem* system) const {
  system->reset(problem_);
  for (int k = 0; k < problem_.num_cycles(); ++k) {
    if (active.position_active[k] == 0) {
      continue;
    }
    system->bb[k].setZero();
    system->gb[k].setZero();
    for (int o = problem_.cycle_begin[k]; o < problem_.cycle_begin[k + 1]; ++o) {
      if (active.obs_used[o] == 0) {
        continue;
      }
      const Observation& obs = problem_.obs[o];
      const Vec2 d = state.transponder[obs.transponder] - state.position[k];
      const double dz = problem_.height_difference[obs.transponder];
      const double r2 = obs.range_m * obs.range_m;
      const double w = 10.0 / r2;
      const double f = r2 - d.squaredNorm() - dz * dz;
      // F = w f^2, df/dT = -2d, df/dB = 2d, d2f/dT2 = d2f/dB2 = -2I, d2f/dTdB = 2I.
      // Hessian of F: 2w (grad f grad f^T + f * Hess f).
      const Mat2 outer = 8.0 * w * d * d.transpose();
      const Mat2 curvature = 4.0 * w * f * Mat2::Identity();
      system->tt[obs.transponder] += outer - curvature;
      system->bb[k] += outer - curvature;
      system->tb[o] = -outer + curvature;
      system->gt[obs.transponder] += -4.0 * w * f * d;
      system->gb[k] += 4.0 * w * f * d;
    }
  }
  // The quartic penalty: gradient 4 gamma delta^3, curvature 12 gamma delta^2,
  // which vanishes at the minimum (see docs/solver.md).
  for (int t = 0; t < problem_.num_transponders(); ++t) {
    if (state.transponder_active[t] == 0) {
      continue;
    }
    for (int c = 0; c < 2; ++c) {
      if (problem_.fixed[t][c]) {
        const double delta = state.transponder[t](c) - problem_.known[t](c);
        system->gt[t](c) += 4.0 * gamma_ * delta * delta * delta;
        system->tt[t](c, c) += 12.0 * gamma_ * delta * delta;
      }
    }
  }
}

}  // namespace lprcal::internal
