#pragma once
// The two objectives over a Problem, each able to evaluate its cost and fill a
// BlockSystem (gradient and Hessian or its Gauss-Newton approximation).

#include <algorithm>
#include <cmath>

#include "block_system.h"
#include "lprcal/solve.h"
#include "problem.h"

namespace lprcal::internal {

// rho(s) of s = e^2, Ceres' convention: cost = 1/2 sum rho(e^2).
struct RobustLoss {
  Loss type = Loss::kCauchy;
  double scale = 0.1;  // metres
  // Where positive, the scale of the residuals whose measured range is shorter
  // than predicted (e = predicted - measured > 0), `scale` staying that of the
  // longer ones. Multipath only lengthens a range: a symmetric loss lets a
  // cycle's position settle where a reflected range fits and its clean
  // neighbours are left too short, which a wide scale on that side resists
  // while still bounding the rare gross error. The sides agree at e = 0 up to
  // the third derivative (rho = e^2 - e^4 / (2 c^2) + ...), so the objective
  // stays smooth and the IRLS weight continuous. Not unbiased: on Gaussian
  // noise alone its minimum lies 0.067 sigma short of the mean (c = 3 sigma,
  // the shorter side 4c), see docs/solver.md for where it is used.
  double shorter_scale = 0.0;  // metres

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
  // The same of one residual e = predicted - measured, with its side's scale.
  double residual_rho(double e) const {
    return e > 0.0 && one_sided() ? shorter_side().rho(e * e) : rho(e * e);
  }
  double residual_weight(double e) const {
    return e > 0.0 && one_sided() ? shorter_side().weight(e * e) : weight(e * e);
  }
  // d^2 (rho(e^2) / 2) / de^2, the loss's own curvature in the residual, where
  // that is at least kSecondOrderFloor of the IRLS weight; that much of the
  // weight beyond. Cauchy: (1 - x) / (1 + x)^2 for x = e^2 / c^2, against the
  // IRLS weight 1 / (1 + x): a range at one sigma (x = 1/9, c being the
  // solve's 3 sigma) curves 20 % less than IRLS says, so IRLS steps fall short
  // and LM converges linearly near the minimum (gain ratios of 1.5-1.8 on the
  // port's last refinement). Beyond x = 1 the curvature is negative; the floor
  // keeps every block positive definite there, as IRLS does (Ceres drops
  // rho'' for that reason).
  static constexpr double kSecondOrderFloor = 0.3;
  double second_order_weight(double s) const {
    const double c2 = scale * scale;
    switch (type) {
      case Loss::kCauchy: {
        const double x = s / c2;
        return std::max((1.0 - x) / ((1.0 + x) * (1.0 + x)), kSecondOrderFloor / (1.0 + x));
      }
      case Loss::kHuber:
        return s <= c2 ? 1.0 : kSecondOrderFloor * scale / std::sqrt(s);
      case Loss::kNone:
        return 1.0;
    }
    return 1.0;
  }
  double residual_second_order_weight(double e) const {
    return e > 0.0 && one_sided() ? shorter_side().second_order_weight(e * e)
                                  : second_order_weight(e * e);
  }
  bool one_sided() const { return shorter_scale > 0.0 && shorter_scale != scale; }
  // The loss of the residuals whose measured range is shorter than predicted.
  RobustLoss shorter_side() const {
    return one_sided() ? RobustLoss{type, shorter_scale, 0.0} : RobustLoss{type, scale, 0.0};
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
      : loss_(loss),
        longer_(1.0 / (loss.scale * loss.scale)),
        shorter_(loss.one_sided() ? 1.0 / (loss.shorter_scale * loss.shorter_scale)
                                  : longer_.inverse_c2),
        one_sided_(loss.one_sided()) {}
  // s = e^2 of a residual on the side of `scale`.
  void add(double s) {
    if (loss_.type != Loss::kCauchy) {
      other_ += loss_.rho(s);
      return;
    }
    longer_.add(s);
  }
  // A residual e = predicted - measured, on its side's scale.
  void add_residual(double e) {
    if (loss_.type != Loss::kCauchy) {
      other_ += loss_.residual_rho(e);
      return;
    }
    if (one_sided_ && e > 0.0) {
      shorter_.add(e * e);
    } else {
      longer_.add(e * e);
    }
  }
  double total() const {
    return loss_.type == Loss::kCauchy ? longer_.total() + shorter_.total() : other_;
  }

 private:
  // c^2 log prod (1 + s / c^2) of one scale.
  struct Product {
    explicit Product(double inverse_c2_value) : inverse_c2(inverse_c2_value) {}
    void add(double s) {
      const double factor = 1.0 + s * inverse_c2;
      if (!(factor < 1e100)) {  // huge, infinite or NaN: straight into the logarithm
        log_sum += std::log(factor);
        return;
      }
      product *= factor;
      if (product > 1e150) {
        log_sum += std::log(product);
        product = 1.0;
      }
    }
    double total() const { return (log_sum + std::log(product)) / inverse_c2; }

    double inverse_c2;
    double product = 1.0;
    double log_sum = 0.0;
  };

  RobustLoss loss_;
  Product longer_;
  Product shorter_;
  bool one_sided_;
  double other_ = 0.0;
};

class Objective {
 public:
  virtual ~Objective() = default;
  virtual double cost(const State& state, const ActiveSet& active) const = 0;
  virtual void linearize(const State& state, const ActiveSet& active,
                         BlockSystem* system) const = 0;
  // Each active cycle's own share of the cost, its ranges' terms, with the
  // transponders of `state` and the cycles at `positions` (the rest of
  // *per_cycle untouched), where the objective is a sum over cycles given the
  // transponders; false where it is not.
  virtual bool cycle_costs(const State& /*state*/, const std::vector<Vec2>& /*positions*/,
                           const ActiveSet& /*active*/, std::vector<double>* /*per_cycle*/) const {
    return false;
  }
  // Cycle k's share with its position at `position` (cycle_costs true only).
  virtual double cycle_cost(const State& /*state*/, const ActiveSet& /*active*/, int /*k*/,
                            const Vec2& /*position*/) const {
    return 0.0;
  }
  // Moves *position, cycle k's, to lower the cycle's own share with the
  // transponders of `state` held, by damped Gauss-Newton steps on that share
  // alone, each kept only where it lowers it (cycle_costs true only).
  // Returns how much the share fell, 0 where it did not move.
  virtual double settle_position(const State& /*state*/, const ActiveSet& /*active*/, int /*k*/,
                                 Vec2* /*position*/) const {
    return 0.0;
  }
};

// sum (w (coordinate - prior))^2 over the free coordinates with a prior
// (Problem::prior_weight), in squared metres of range.
double prior_cost(const Problem& problem, const State& state, const ActiveSet& active);

// How a range's robust loss enters the Hessian blocks (never the gradient, so
// never the minimum). kIrls: its weight rho' alone, safe from any start.
// kSecondOrder: RobustLoss::second_order_weight, for a refinement that starts
// near its minimum (the final one, and since stop 22 the screenings): on the
// port the final one ends in 7 iterations instead of 18 at the same survey.
// Its model does not majorise the loss, as IRLS's does, so a step can fall
// short of it: from a start decimetres off, most ranges in the loss's tail,
// it was slower than IRLS (the loop's oracle start: 44 iterations instead of
// 34), and on the container terminal its second and third steps fell short,
// the damping rose, and the run stopped with a flat direction unfinished
// (2.80 mm RMS against 2.53). It is run with
// IRLS as the fallback of levenberg_marquardt, which takes over at the first
// step that fails with the cycles it made worse held back.
enum class LossCurvature { kIrls, kSecondOrder };

// sum rho((|T - B| - r)^2) / 2 over the used observations, plus the priors'
// squares / 2; Gauss-Newton with IRLS weights or the loss's curvature.
//
// With `workers` (a SchurSolver's, SchurSolver::workers()) the cycles are
// split over its threads, as the Schur reduction's are: on the full port the
// linearisation and the cost were an eighth of the solve, on one core.
class RangeObjective final : public Objective {
 public:
  RangeObjective(const Problem& problem, RobustLoss loss, WorkerPool* workers = nullptr,
                 LossCurvature curvature = LossCurvature::kIrls)
      : problem_(problem), loss_(loss), workers_(workers), curvature_(curvature) {}
  double cost(const State& state, const ActiveSet& active) const override;
  void linearize(const State& state, const ActiveSet& active, BlockSystem* system) const override;
  bool cycle_costs(const State& state, const std::vector<Vec2>& positions, const ActiveSet& active,
                   std::vector<double>* per_cycle) const override;
  double cycle_cost(const State& state, const ActiveSet& active, int k,
                    const Vec2& position) const override;
  double settle_position(const State& state, const ActiveSet& active, int k,
                         Vec2* position) const override;

 private:
  const Problem& problem_;
  RobustLoss loss_;
  WorkerPool* workers_;
  LossCurvature curvature_;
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
