#pragma once
// The two objectives over a Problem, each able to evaluate its cost and fill a
// BlockSystem (gradient and Hessian or its Gauss-Newton approximation).

#include <cmath>

#include "block_system.h"
#include "lprcal/solve.h"
#include "problem.h"

namespace lprcal::internal {

// rho(s) of s = e^2, Ceres' convention: cost = 1/2 sum rho(e^2).
struct RobustLoss {
  Loss type = Loss::kCauchy;
  double scale = 0.1;  // metres

  double rho(double s) const;
  // rho'(s): the IRLS weight. Inline: it is called once per range of every
  // linearisation (2.4 % of the full port's solve as a call).
  double weight(double s) const {
    const double c2 = scale * scale;
    switch (type) {
      case Loss::kCauchy:
        return 1.0 / (1.0 + s / c2);
      case Loss::kHuber:
        return s <= c2 ? 1.0 : scale / std::sqrt(s);
      case Loss::kNone:
        return 1.0;
    }
    return 1.0;
  }
};

// Sum of rho(s) over many residuals. For the Cauchy loss, sum c^2 log1p(s / c^2)
// is c^2 log prod (1 + s / c^2): a multiplication per residual instead of a
// log1p, which was a sixth of a whole solve's instructions. The product is
// flushed into the logarithm before it could overflow, so it is as exact as
// the sum (relative error about n * 1e-16).
class RhoSum {
 public:
  explicit RhoSum(const RobustLoss& loss)
      : loss_(loss), inverse_c2_(1.0 / (loss.scale * loss.scale)) {}
  void add(double s) {
    if (loss_.type != Loss::kCauchy) {
      other_ += loss_.rho(s);
      return;
    }
    const double factor = 1.0 + s * inverse_c2_;
    if (!(factor < 1e100)) {  // huge, infinite or NaN: straight into the logarithm
      log_sum_ += std::log(factor);
      return;
    }
    product_ *= factor;
    if (product_ > 1e150) {
      log_sum_ += std::log(product_);
      product_ = 1.0;
    }
  }
  double total() const {
    return loss_.type == Loss::kCauchy ? (log_sum_ + std::log(product_)) / inverse_c2_ : other_;
  }

 private:
  RobustLoss loss_;
  double inverse_c2_;
  double product_ = 1.0;
  double log_sum_ = 0.0;
  double other_ = 0.0;
};

class Objective {
 public:
  virtual ~Objective() = default;
  virtual double cost(const State& state, const ActiveSet& active) const = 0;
  virtual void linearize(const State& state, const ActiveSet& active,
                         BlockSystem* system) const = 0;
};

// sum (w (coordinate - prior))^2 over the free coordinates with a prior
// (Problem::prior_weight), in squared metres of range.
double prior_cost(const Problem& problem, const State& state, const ActiveSet& active);

// sum rho((|T - B| - r)^2) / 2 over the used observations, plus the priors'
// squares / 2; Gauss-Newton with IRLS weights.
//
// With `workers` (a SchurSolver's, SchurSolver::workers()) the cycles are
// split over its threads, as the Schur reduction's are: on the full port the
// linearisation and the cost were an eighth of the solve, on one core.
class RangeObjective final : public Objective {
 public:
  RangeObjective(const Problem& problem, RobustLoss loss, WorkerPool* workers = nullptr)
      : problem_(problem), loss_(loss), workers_(workers) {}
  double cost(const State& state, const ActiveSet& active) const override;
  void linearize(const State& state, const ActiveSet& active, BlockSystem* system) const override;

 private:
  // Runs body(worker, begin, end) over the cycles, split over the workers if any.
  template <typename Body>
  void for_cycles(const Body& body) const;

  const Problem& problem_;
  RobustLoss loss_;
  WorkerPool* workers_;
  // Per worker but the first: its transponder blocks and cost, summed after
  // (kept between calls so that an LM iteration allocates nothing).
  mutable std::vector<std::vector<Mat2>> partial_tt_;
  mutable std::vector<std::vector<Vec2>> partial_gt_;
  mutable std::vector<double> partial_cost_;
};

// The paper's F: sum w (r^2 - |T - B|^2 - dz^2)^2, w = 10 / r^2, plus
// gamma * sum (coordinate - known)^4 over the known coordinates. Exact Hessian.
class SeedObjective final : public Objective {
 public:
  SeedObjective(const Problem& problem, double gamma) : problem_(problem), gamma_(gamma) {}
  double cost(const State& state, const ActiveSet& active) const override;
  void linearize(const State& state, const ActiveSet& active, BlockSystem* system) const override;

 private:
  const Problem& problem_;
  double gamma_;
};

}  // namespace lprcal::internal
