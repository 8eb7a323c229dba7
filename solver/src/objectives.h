#pragma once
// The two objectives over a Problem, each able to evaluate its cost and fill a
// BlockSystem (gradient and Hessian or its Gauss-Newton approximation).

#include "block_system.h"
#include "lprcal/solve.h"
#include "problem.h"

namespace lprcal::internal {

// rho(s) of s = e^2, Ceres' convention: cost = 1/2 sum rho(e^2).
struct RobustLoss {
  Loss type = Loss::kCauchy;
  double scale = 0.1;  // metres

  double rho(double s) const;
  double weight(double s) const;  // rho'(s): the IRLS weight
};

class Objective {
 public:
  virtual ~Objective() = default;
  virtual double cost(const State& state, const ActiveSet& active) const = 0;
  virtual void linearize(const State& state, const ActiveSet& active,
                         BlockSystem* system) const = 0;
};

// sum rho((|T - B| - r)^2) / 2 over the used observations; Gauss-Newton with IRLS weights.
class RangeObjective final : public Objective {
 public:
  RangeObjective(const Problem& problem, RobustLoss loss) : problem_(problem), loss_(loss) {}
  double cost(const State& state, const ActiveSet& active) const override;
  void linearize(const State& state, const ActiveSet& active, BlockSystem* system) const override;

 private:
  const Problem& problem_;
  RobustLoss loss_;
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
