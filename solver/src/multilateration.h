#pragma once
// Locating one point (a position from located transponders, or a transponder
// from located positions) from slant ranges: closed form, then robust Gauss-Newton.

#include <vector>

#include "objectives.h"
#include "problem.h"

namespace lprcal::internal {

struct Anchor {
  Vec2 point;
  double range_m = 0.0;  // slant range
  double dz = 0.0;       // height difference between the point and the anchor
};

// Anchors for placing a position: the active transponders among the
// observations of cycle k (all of them, those `allowed`, or those listed).
std::vector<Anchor> anchors_from_transponders(const Problem& problem, const State& state, int k);
std::vector<Anchor> anchors_from_transponders(const Problem& problem, const State& state, int k,
                                              const std::vector<char>& allowed);
std::vector<Anchor> anchors_from_transponders(const Problem& problem, const State& state,
                                              const std::vector<int>& observations);
// Anchors for placing a transponder: the active positions among the listed
// observations of it.
std::vector<Anchor> anchors_from_positions(const Problem& problem, const State& state,
                                           const std::vector<int>& observations);

// Whether the lines of sight of cycle k's allowed ranges to located
// transponders cross enough to fix it: the weaker eigenvalue of sum u u^T (u
// the unit line of sight) must be kMinCycleInformation or more, a sigma
// across that direction under 14 range sigmas. Ranging a row of transponders
// from nearly in line with it, the full port's cycle 153565 was fixed to
// 6.5 m across (2e-5): it wandered 0.4-0.9 m along its valley each iteration
// and held the drive's refinements a dozen iterations after the rest had
// settled (docs/performance.md). At 1e-3 the container terminal's cycle
// 542679 (three ranges) passed, then slid along its valley during the
// refinements (the eigenvalue of its horizontal unit lines of sight between
// 7e-5 and 4e-3). It was the worst cycle of every step the terminal's
// refinements rejected or gained little from, and the damping it forced left
// the final refinement short of the minimum: 11 iterations and 2.58 mm RMS
// at 1e-3, 7 iterations and 2.48 mm at 5e-3.
constexpr double kMinCycleInformation = 5e-3;
bool lines_of_sight_cross(const Problem& problem, const std::vector<char>& allowed,
                          const State& state, int k);

struct Line {
  Vec2 centre = Vec2::Zero();
  Vec2 direction = Vec2::UnitX();
  double along_spread = 0.0;   // standard deviation along the line
  double across_spread = 0.0;  // standard deviation across it
};

// Principal axis of the anchors' points.
Line principal_line(const std::vector<Anchor>& anchors);

// Mirror image of `point` about `line`.
Vec2 mirror(const Line& line, const Vec2& point);

// Linear least squares on |P - A|^2 = r^2 - dz^2 with the unknown |P|^2
// eliminated. With anchors (nearly) on a line the side is undecidable: the
// solution and its mirror are both returned. `count` is 0 if no solution.
struct LinearFix {
  int count = 0;
  Vec2 candidates[2];
};
LinearFix linear_multilateration(const std::vector<Anchor>& anchors);

struct PointFit {
  Vec2 point = Vec2::Zero();
  double cost = 0.0;                 // 1/2 sum rho(e^2)
  double median_abs_residual = 0.0;  // metres
  Mat2 information = Mat2::Zero();   // sum u u^T of the inliers (weights applied)
  bool converged = false;
};
// Robust Gauss-Newton from `start`. With `prior_weight` > 0 the cost gains
// prior_weight / 2 * |P - prior|^2: a motion prior that holds the directions
// the ranges leave weak (lines of sight nearly parallel) near the prediction.
PointFit fit_point(const std::vector<Anchor>& anchors, const Vec2& start, const RobustLoss& loss,
                   int max_iterations = 30, const Vec2& prior = Vec2::Zero(),
                   double prior_weight = 0.0);

// Ranges that agree with `point` within `inlier_limit`, less two for each
// that is shorter than the point allows: reflections only ever lengthen a
// range, so a short one speaks against the point, a long one hardly at all.
int consensus_score(const std::vector<Anchor>& anchors, const Vec2& point, double inlier_limit);

// Locates a point from anchors alone: closed form, robust fit, the same from
// the mirror image about the anchors' line, and once more from the closed
// form of the anchors that fit (so a few wild ranges do not pick the start).
// `mirror_cost` is the robust cost of the best fit on the other side: close
// to `best.cost` when the anchors cannot tell the sides apart.
struct LocatedPoint {
  bool ok = false;
  PointFit best;
  double mirror_cost = 0.0;
};
LocatedPoint locate_point(const std::vector<Anchor>& anchors, const RobustLoss& loss);

}  // namespace lprcal::internal
