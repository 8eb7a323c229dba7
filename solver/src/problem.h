#pragma once
// The solver's internal view of a drive: transponders and cycles as dense
// indices, observations grouped by cycle (cache-friendly: one cycle's ranges
// are contiguous, which is the order every stage walks them in).

#include <Eigen/Core>
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <string>
#include <tuple>
#include <utility>
#include <vector>

#include "lprcal/drive.h"
#include "lprcal/site.h"

namespace lprcal::internal {

using Vec2 = Eigen::Vector2d;
using Mat2 = Eigen::Matrix2d;

// The 2 x 2 symmetric systems of one point or one cycle, in closed form:
// Eigen's LDLT with its condition estimate took 6 % of the samples of a
// port-sized solve for them (docs/performance.md).

// Inverse of a symmetric 2 x 2 block; false if it is not positive definite
// (or singular to working precision against its diagonal).
inline bool invert_spd(const Mat2& m, Mat2* inverse) {
  const double det = m(0, 0) * m(1, 1) - m(0, 1) * m(1, 0);
  const double scale = std::max(std::abs(m(0, 0)), std::abs(m(1, 1)));
  if (!(m(0, 0) > 0.0) || !(det > 1e-14 * scale * scale)) {
    return false;
  }
  *inverse << m(1, 1), -m(0, 1), -m(1, 0), m(0, 0);
  *inverse /= det;
  return true;
}

// x = m^-1 b for a symmetric 2 x 2 m; false if m is not positive definite
// or its reciprocal condition number in the 1-norm, det / |m|_1^2 for a
// symmetric 2 x 2, is not above `min_rcond`. `x` is untouched then.
inline bool solve_spd(const Mat2& m, const Vec2& b, Vec2* x, double min_rcond = 1e-14) {
  const double det = m(0, 0) * m(1, 1) - m(0, 1) * m(1, 0);
  const double norm1 =
      std::max(std::abs(m(0, 0)) + std::abs(m(1, 0)), std::abs(m(0, 1)) + std::abs(m(1, 1)));
  if (!(m(0, 0) > 0.0) || !(det > min_rcond * norm1 * norm1)) {
    return false;
  }
  *x << (m(1, 1) * b(0) - m(0, 1) * b(1)) / det, (m(0, 0) * b(1) - m(1, 0) * b(0)) / det;
  return x->allFinite();
}

struct Observation {
  int transponder = 0;   // dense transponder index
  double range_m = 0.0;  // measured slant range
  int drive_index = 0;   // index into Drive::ranges
};

struct Problem {
  // Transponders, dense index -> id; sorted by id.
  std::vector<int> transponder_ids;
  std::vector<double> height_difference;   // h_i - H
  std::vector<std::array<bool, 2>> fixed;  // known x / y
  std::vector<Vec2> known;                 // values of the known coordinates
  // Per coordinate: 0 for a site-file known coordinate (held exactly), else
  // range_sigma / prior_sigma of a prior (Site::priors) on it: the prior is
  // then the residual weight * (coordinate - known), in metres of range, and
  // the coordinate is estimated. A prior counts as known for the frame and
  // the start values, which it fixes as the site file's coordinates would.
  std::vector<std::array<double, 2>> prior_weight;
  // Cycles, dense index -> cycle number; sorted by cycle.
  std::vector<std::int64_t> cycle_ids;
  std::vector<double> cycle_time;
  // Observations of cycle k are obs[cycle_begin[k] .. cycle_begin[k + 1]).
  std::vector<int> cycle_begin;
  std::vector<Observation> obs;
  std::vector<int> obs_cycle;  // cycle index of each observation
  // Several drives in one (Drive::parts): the drive of each cycle index and
  // each drive's name; one drive (index 0) otherwise.
  std::vector<int> cycle_drive;
  std::vector<std::string> drive_names;
  std::vector<int> flagged_by_unit;  // per transponder: ranges with error_code != 0
  // Per observation: far above its transponder's range series (range_series.h),
  // never used. All zero unless the solve filtered the series.
  std::vector<char> multipath;

  int num_transponders() const { return static_cast<int>(transponder_ids.size()); }
  int num_cycles() const { return static_cast<int>(cycle_ids.size()); }
  int num_obs() const { return static_cast<int>(obs.size()); }
  int num_drives() const { return std::max(1, static_cast<int>(drive_names.size())); }
  // Where observation o's range offset sits in RangeCalibration::offset_m:
  // one entry per drive and transponder.
  int offset_slot(int o) const {
    return drive_of_cycle(obs_cycle[o]) * num_transponders() + obs[o].transponder;
  }
  // Problems built by hand (the start values' sub-problems) have one drive.
  int drive_of_cycle(int k) const { return cycle_drive.empty() ? 0 : cycle_drive[k]; }
  bool has_prior(int t, int c) const { return fixed[t][c] && prior_weight[t][c] > 0.0; }
  // Held exactly: a site-file known coordinate, not a prior.
  bool held(int t, int c) const { return fixed[t][c] && prior_weight[t][c] == 0.0; }
  bool fully_known(int t) const { return held(t, 0) && held(t, 1); }
};

// Unknowns and which of them take part. Inactive entries are not estimated
// (not yet located, or not observable) and their observations are skipped.
struct State {
  std::vector<Vec2> transponder;
  std::vector<Vec2> position;
  std::vector<char> transponder_active;
  std::vector<char> position_active;

  void resize(const Problem& problem) {
    transponder.assign(problem.num_transponders(), Vec2::Zero());
    position.assign(problem.num_cycles(), Vec2::Zero());
    transponder_active.assign(problem.num_transponders(), 0);
    position_active.assign(problem.num_cycles(), 0);
  }
};

// Builds the problem. Throws InputError for inputs that contradict each other
// (site entries not in the drive, too few known coordinates, a range shorter
// than the height difference it must span).
Problem build_problem(const Drive& drive, const Site& site);

// The straight line through the located cycles around cycle k, k itself left
// out: up to three each side within two seconds of its instant, by least
// squares in time relative to k's instant. The drive is smooth, so
// it says where the antenna was at k and how fast it moved. `fitted` is
// false where k has no time or the neighbours fix no line; callers ask for
// the sides they need.
struct NeighbourLine {
  bool fitted = false;
  int before = 0;  // located neighbours used on each side
  int after = 0;
  Vec2 at_cycle = Vec2::Zero();  // the line at k's instant
  Vec2 velocity = Vec2::Zero();
};
NeighbourLine fit_neighbour_line(const Problem& problem, const State& state, int k);

// Calls visit(j, position) for the located cycles j around cycle k, nearest
// first, before k and then after it: up to `side` each side within `window`
// seconds of k's instant. `located(j)` is j's position, or nullptr where j is
// not located. Returns how many it visited before and after k.
template <typename Located, typename Visit>
std::pair<int, int> visit_neighbours(const Problem& problem, int k, int side, double window,
                                     const Located& located, const Visit& visit) {
  const double t0 = problem.cycle_time[k];
  int before = 0;
  for (int j = k - 1; j >= 0 && before < side && t0 - problem.cycle_time[j] <= window; --j) {
    if (const Vec2* position = located(j); position != nullptr) {
      visit(j, *position);
      ++before;
    }
  }
  int after = 0;
  for (int j = k + 1;
       j < problem.num_cycles() && after < side && problem.cycle_time[j] - t0 <= window; ++j) {
    if (const Vec2* position = located(j); position != nullptr) {
      visit(j, *position);
      ++after;
    }
  }
  return {before, after};
}

// fit_neighbour_line with the located cycles read through `located(j)`: cycle
// j's position, or nullptr where j is not located; k itself enters at
// `own_position` unless that is nullptr. For a caller that places cycles on
// several threads and must say which placements a cycle may see.
template <typename Located>
NeighbourLine fit_neighbour_line_through(const Problem& problem, int k, const Vec2* own_position,
                                         const Located& located) {
  constexpr double kWindow = 2.0;  // seconds each side
  constexpr int kSide = 3;         // located neighbours each side
  NeighbourLine line;
  const double t0 = problem.cycle_time[k];
  if (!std::isfinite(t0)) {
    return line;
  }
  double sw = 0.0;
  double st = 0.0;
  double stt = 0.0;
  Vec2 sp = Vec2::Zero();
  Vec2 stp = Vec2::Zero();
  auto add = [&](int j, const Vec2& position) {
    const double u = problem.cycle_time[j] - t0;
    sw += 1.0;
    st += u;
    stt += u * u;
    sp += position;
    stp += u * position;
  };
  if (own_position != nullptr) {
    add(k, *own_position);
  }
  std::tie(line.before, line.after) = visit_neighbours(problem, k, kSide, kWindow, located, add);
  const double denominator = sw * stt - st * st;
  if (!(denominator > 1e-12)) {
    return line;
  }
  line.fitted = true;
  line.at_cycle = (stt * sp - st * stp) / denominator;
  line.velocity = (sw * stp - st * sp) / denominator;
  return line;
}

// Slant range predicted for observation `o` of cycle `k`.
inline double predicted_range(const Problem& problem, const State& state, const Observation& o,
                              int k) {
  const Vec2 d = state.transponder[o.transponder] - state.position[k];
  const double dz = problem.height_difference[o.transponder];
  return std::sqrt(d.squaredNorm() + dz * dz);
}

}  // namespace lprcal::internal
