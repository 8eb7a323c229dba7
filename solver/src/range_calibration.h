#pragma once
// Range offset and scale as unknowns of the final refinement:
// measured = scale * |T - B| + offset, with the offset one for all ranges,
// one per transponder or one per drive (several drives in one solve). They join the free
// transponder coordinates as reduced coordinates (the positions are eliminated per cycle, as in the
// SchurSolver); the reduced system is dense, of size 2p + (offsets) + (scale).

#include <array>
#include <string>
#include <vector>

#include "lprcal/site.h"
#include "lprcal/survey.h"
#include "objectives.h"
#include "problem.h"

namespace lprcal::internal {

struct RangeCalibration {
  // Per drive and transponder (Problem::offset_slot); a global offset is the
  // same everywhere, one per drive the same across a drive's transponders.
  std::vector<double> offset_m;
  double scale = 1.0;

  static RangeCalibration identity(const Problem& problem) {
    RangeCalibration calibration;
    calibration.offset_m.assign(
        static_cast<std::size_t>(problem.num_drives()) * problem.num_transponders(), 0.0);
    return calibration;
  }
};

// Ranges polled one after another during a cycle, moved to the cycle's instant
// along the reconstructed drive: each cycle's velocity is fitted to the
// located positions within a second or two around it, and a range measured
// dt after the cycle's instant loses |T - (B + v dt)| - |T - B|. `measured` is
// the problem of the drive as measured (build_problem of it); ranges of
// cycles or transponders not located keep their value in `aligned` (the
// series curve's alignment).
Problem motion_corrected_problem(const Problem& measured, const Problem& aligned,
                                 const Drive& drive, const State& state);

// `problem` with every range corrected to the true slant range: (r - offset) / scale.
Problem corrected_problem(const Problem& raw, const RangeCalibration& calibration);

struct RangeCalibrationEstimate {
  bool ok = false;
  std::string message;  // why not, naming the unknown the drive cannot observe
  std::string field;    // "calibration.range_offset" or "calibration.range_scale"
  std::vector<RangeCalibrationResult> results;  // sigmas at the stated range sigma
  // Covariance of every transponder with the calibration and the positions
  // marginalised, in units of the range variance (multiply by sigma^2).
  std::vector<Mat2> transponder_covariance;
  int iterations = 0;
};

// Joint Gauss-Newton/Levenberg-Marquardt over the free transponder
// coordinates, the active positions and the calibration, on the allowed
// ranges of `raw` (ranges as measured), from `state` and `calibration`.
// Prior coordinates (Problem::has_prior) are unknowns with their prior
// residuals, so the covariance has the priors in it.
// Updates both. `variance_factor` scales the reported sigmas (>= 1).
RangeCalibrationEstimate estimate_range_calibration(const Problem& raw, const Site& site,
                                                    const std::vector<char>& allowed,
                                                    const RobustLoss& loss, State* state,
                                                    RangeCalibration* calibration);

// How well the ranges alone would place each known coordinate (index 0: x,
// 1: y) of each transponder, were it freed, with the calibration of `site`
// estimated with it: the 1-sigma of that coordinate in metres at the site's
// range sigma, from the plain least-squares information at `state` and
// `calibration`; infinite where the information is singular without it, NaN
// for coordinates that are not known (or are priors). A known value that
// alone fixes the range scale (the other known values fix only the frame)
// cannot be checked by the ranges: a wrong one scales the whole survey and
// every range still fits.
std::vector<std::array<double, 2>> freed_known_coordinate_sigmas(
    const Problem& raw, const Site& site, const std::vector<char>& allowed, const State& state,
    const RangeCalibration& calibration);

}  // namespace lprcal::internal
