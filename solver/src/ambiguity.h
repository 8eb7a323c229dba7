#pragma once
// Degenerate geometry after the solve: a transponder seen only from a
// straight stretch of the drive has a mirror image about that stretch that
// fits its ranges as well, and one seen from positions that do not fix it has
// a covariance too wide to mean a position. Both are decided per
// transponder, from the antenna positions that actually ranged it.

#include <array>
#include <functional>
#include <vector>

#include "lprcal/site.h"
#include "lprcal/survey.h"
#include "multilateration.h"
#include "problem.h"

namespace lprcal::internal {

struct MirrorTest {
  bool tested = false;
  Vec2 alternative = Vec2::Zero();  // the other candidate, re-fitted
  // (cost of the alternative - cost of the solution) / sigma0^2 over the
  // transponder's used ranges with the drive held: chi-square distributed
  // with one degree of freedom when the two fit alike.
  double cost_difference = 0.0;
  bool distinct = false;  // the re-fit stayed on the other side, not fell back
};

// Reflects transponder `t` about the line fitted to the antenna positions of
// its used ranges, re-fits it from there with the drive and its known
// coordinate (if any) held, and compares the two least-squares costs in units
// of `sigma0_squared`.
MirrorTest test_mirror_image(const Problem& problem, const State& state,
                             const std::vector<char>& allowed, int t, double sigma0_squared);

// The chi-square (one degree of freedom, 99.9 %) below which the mirror
// image is taken to fit as well as the solution.
inline constexpr double kMirrorChiSquare = 10.83;

// The same on given anchors; two candidates closer than `same_point_m` are
// one (`distinct` false).
MirrorTest test_mirror_with_anchors(const std::vector<Anchor>& anchors, const Vec2& solved,
                                    const std::array<bool, 2>& fixed, const Vec2& known,
                                    double sigma0_squared, double same_point_m);

// The mirror image fits as well as the solution: `cost_difference` (in units
// of sigma0^2) below kMirrorChiSquare, or below one range variance per range.
bool mirror_fits_alike(double cost_difference, std::size_t ranges);

// Refines the whole survey (drive and transponders) from `state` over the
// ranges the solve kept and returns the final cost, 1/2 sum rho(e^2) in m^2,
// or NaN if the refinement failed.
using JointRefinement = std::function<double(State* state)>;

// One transponder as the decision sees it, whichever solver placed it.
struct TransponderGeometry {
  std::vector<Anchor> anchors;  // the antenna positions of its used ranges
  Vec2 solved = Vec2::Zero();
  std::array<bool, 2> fixed = {false, false};  // held at `known`
  Vec2 known = Vec2::Zero();
};

// Refines the whole survey from its solution, with transponder `t` first
// moved to `*position` (t < 0: from the solution as it is), and returns the
// final cost, 1/2 sum rho(e^2) in m^2, or NaN if the refinement failed; the
// refined position of `t` is left in `*position`.
using RefinementFrom = std::function<double(int t, Vec2* position)>;

// Re-decides the status of every located transponder of a converged survey:
// `ambiguous` (both candidates in the row) where the mirror image fits as
// well, the mirror image adopted where it fits decisively better, and
// `unobservable` where the 95 % radius is too large against the distances it
// was measured over for a linearised covariance to describe it. Recounts the
// summary's statuses. `geometry` and the survey's rows are indexed alike.
//
// The mirror image is first re-fitted with the drive held (cheap); where it
// falls back to the solution the drive decides the side. Elsewhere the whole
// survey is refined from the mirrored state, since a drive reconstructed with
// the transponder on one side has bent to it, and the two joint costs are
// compared: (cost difference) / sigma0^2 against kMirrorChiSquare.
// The rows' own tests run on `threads` (SolveOptions::threads' meaning).
void classify_degenerate_geometry(const std::vector<TransponderGeometry>& geometry,
                                  const Site& site, const RefinementFrom& refine_from,
                                  Survey* survey, int threads = 1);

// The same for the per-cycle survey: its geometry from the cycles' positions.
void classify_degenerate_geometry(const Problem& problem, const Site& site, const State& state,
                                  const std::vector<char>& allowed,
                                  const JointRefinement& refine_jointly, Survey* survey,
                                  int threads = 1);

}  // namespace lprcal::internal
