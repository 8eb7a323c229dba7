#pragma once
// Each transponder's ranges as a time series, before any geometry is known:
// a robust local regression over the series finds the ranges far above it
// (reflections only lengthen a path) and, where a cycle's ranges were polled
// one after another, moves every range to its cycle's instant along the
// curve, so that the per-cycle model (one antenna position per cycle) holds.

#include <Eigen/Core>
#include <vector>

#include "lprcal/drive.h"

namespace lprcal::internal {

struct RangeSeriesOptions {
  double range_sigma_m = 0.03;
  // A range this many robust sigmas above its curve is taken for multipath.
  double multipath_sigmas = 5.0;
  // Never flag less than this above the curve: the curve itself is uncertain.
  double multipath_min_m = 0.15;
  // Threads the transponders' series are filtered on; 0: every core.
  int threads = 1;
};

struct RangeSeries {
  // Per range of the drive: the range moved to its cycle's instant (the
  // measured range where there is nothing to move or no curve to move along).
  std::vector<double> aligned_range_m;
  // Per range: far above the curve of its transponder's series.
  std::vector<char> multipath;
  int multipath_count = 0;
  int aligned_count = 0;             // ranges moved to their cycle's instant
  bool polled_within_cycle = false;  // some cycle's ranges have different instants
};

// A cycle's instant is the time of its first range in drive order (as the
// problem's cycle_time). Drives without time_s are filtered over the cycle
// number and nothing is moved.
RangeSeries filter_range_series(const Drive& drive, const RangeSeriesOptions& options);

// 1 / (|m|_1 |m^-1|_1), exactly; 0 for a singular or non-finite m. The local
// fits refuse a normal matrix below 1e-10.
double reciprocal_condition(const Eigen::Matrix3d& m);

}  // namespace lprcal::internal
